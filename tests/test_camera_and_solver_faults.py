"""Depth-camera and solver faults (#19): frames dropped (no cloud) or delayed (an old cloud), off by default and then
the identity; the SPR observer flags a missed frame, holds or predicts, never outputs NaN; the grasping capture reads
a camera again at its next frame and fuses what arrived; the path planner's injected solver failures never let an
unverified path through (a hold at the start instead)."""
import importlib.util
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.perception import PointCloud
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem

from leafsystems.deformable.observer import ObserverParams, ObserverState, VirtualRopeParams, observer_step
from leafsystems.deformable.perception import to_point_cloud
from leafsystems.sensing.camera_faults import (CameraFaultConfig, CameraFaults, apply_camera_faults, frame_fault,
                                               frame_faults)

ROOT = Path(__file__).resolve().parents[1]
BEFORE_FAULTS = "32e2b12"  # the commit before the camera faults


# -- helpers ----------------------------------------------------------------------------------------------------------

def _rope(t: float, N: int = 20, L: float = 0.02) -> np.ndarray:
    """(N, 3) centre line of a rope at time t (s): an arc that bends and slides along +y at 5 cm/s."""
    s = (np.arange(N) + 0.5) * L
    return np.stack([s - 0.2, 0.05 * t + 0.03 * np.sin(3.0 * s + t), np.full(N, 0.005)], axis=1)


def _clouds(F: int, rng, per_node: int = 6) -> tuple[list, np.ndarray]:
    """Frames 1..F: clouds (M, 3) sampled around the rope of :func:`_rope` at t = k · 0.1 s, and the truth
    (F, N, 3)."""
    truth = np.array([_rope(0.1 * k) for k in range(1, F + 1)])
    clouds = [np.repeat(X, per_node, axis=0) + rng.normal(0.0, 0.002, (len(X) * per_node, 3)) for X in truth]
    return clouds, truth


def _params(**kw) -> ObserverParams:
    return replace(ObserverParams(rope=VirtualRopeParams(table_height=0.0)), **kw)


def _track(params, clouds, X0):
    st = ObserverState(X0.copy(), np.zeros_like(X0), 1e-4)
    X, healthy = [], []
    for Y in clouds:
        st, info = observer_step(st, Y, params)
        X.append(st.X.copy())
        healthy.append(info.healthy)
    return np.array(X), np.array(healthy)


def _module_before(path: str, name: str):
    """``path`` as it was at ``BEFORE_FAULTS`` (the repository's history), as a module; None without it."""
    try:
        text = subprocess.run(["git", "show", f"{BEFORE_FAULTS}:{path}"], cwd=ROOT, capture_output=True, text=True,
                              check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        return None
    spec = importlib.util.spec_from_loader(name, loader=None)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    exec(compile(text, f"{BEFORE_FAULTS}:{path}", "exec"), module.__dict__)
    return module


class _TimeCloud(LeafSystem):
    """A cloud that names its time: 12 points at (t, j · 1 mm, 0) (m)."""

    def __init__(self):
        super().__init__()
        self.DeclareAbstractOutputPort("point_cloud", lambda: AbstractValue.Make(PointCloud()), self._calc)

    def _calc(self, context, output):
        t = context.get_time()
        output.set_value(to_point_cloud(np.stack([np.full(12, t), 1e-3 * np.arange(12), np.zeros(12)], 1)))


# -- the fault model --------------------------------------------------------------------------------------------------

def test_drop_and_delay_rates_and_their_seed():
    """Over 20 000 frames the dropped fraction is the rate (binomial 4σ), the delayed fraction the delay rate of the
    rest; a frame's fault depends on (seed, stream, k) only; off, no frame is touched."""
    c = CameraFaultConfig(drop_rate=0.1, delay_frames=2, delay_rate=0.3, seed=4)
    ks = np.arange(1, 20_001)
    dropped, delay = frame_faults(c, ks)
    assert abs(dropped.mean() - 0.1) < 4 * np.sqrt(0.1 * 0.9 / len(ks))
    assert abs((delay[~dropped] == 2).mean() - 0.3) < 4 * np.sqrt(0.3 * 0.7 / (~dropped).sum())
    assert set(np.unique(delay)) == {0, 2} and not np.any(delay[dropped])
    assert frame_fault(c, 77) == frame_fault(c, 77) and frame_faults(c, [77])[0][0] == frame_fault(c, 77)[0]
    assert not np.array_equal(frame_faults(c, ks[:500], stream=1)[0], dropped[:500])  # streams differ
    assert not np.array_equal(frame_faults(replace(c, seed=5), ks[:500])[0], dropped[:500])
    off = frame_faults(CameraFaultConfig(), ks[:100])
    assert not off[0].any() and not off[1].any() and not CameraFaultConfig().enabled


def test_apply_camera_faults_drops_delays_and_is_the_identity_off():
    rng = np.random.default_rng(0)
    clouds = [(rng.normal(size=(30, 3)), np.array([0.0, 0.0, k])) for k in range(200)]
    same, flags = apply_camera_faults(clouds, CameraFaultConfig())
    assert all(a[0] is b[0] and a[1] is b[1] for a, b in zip(same, clouds)) and not flags["missing"].any()
    out, flags = apply_camera_faults(clouds, CameraFaultConfig(drop_rate=0.3, delay_frames=3, delay_rate=0.5))
    assert 30 < flags["dropped"].sum() < 90 and 40 < (flags["delay"] > 0).sum()
    for i, (P, occ) in enumerate(out):
        assert occ is clouds[i][1]  # the rest of an entry stays the current frame's
        if flags["dropped"][i] or i < flags["delay"][i]:
            assert P.shape == (0, 3) and flags["missing"][i]
        else:
            assert P is clouds[i - flags["delay"][i]][0] and not flags["missing"][i]


@pytest.mark.parametrize("field, value", [("drop_rate", 1.0), ("drop_rate", -0.1), ("drop_rate", float("nan")),
                                          ("delay_frames", -1), ("delay_frames", 1.5), ("delay_rate", 1.5),
                                          ("seed", -2)])
def test_bad_camera_fault_options_are_refused_naming_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        replace(CameraFaultConfig(), **{field: value}).validate()


def test_camera_faults_system_drops_and_delivers_the_cloud_of_k_frames_ago():
    """In a simulated stream (10 Hz): a dropped frame's output is empty and ``healthy`` 0; a delayed one is the
    cloud of the frame ``delay_frames`` before (its points carry their time), ``healthy`` 0; the rest the input."""
    cfg = CameraFaultConfig(drop_rate=0.2, delay_frames=2, delay_rate=0.4, seed=1)
    b = DiagramBuilder()
    src = b.AddSystem(_TimeCloud())
    faults = b.AddSystem(CameraFaults(cfg, 0.1))
    b.Connect(src.get_output_port(), faults.GetInputPort("point_cloud"))
    sim = Simulator(b.Build())
    ctx = faults.GetMyContextFromRoot(sim.get_context())
    seen = {"drop": 0, "delay": 0, "on_time": 0}
    for k in range(1, 61):
        dropped, d = frame_fault(cfg, k)
        for t in (0.1 * k, 0.1 * k + 0.02):  # at frame k's time (its push not yet made), and after it
            sim.AdvanceTo(t)
            P = faults.GetOutputPort("point_cloud").Eval(ctx).xyzs().T
            healthy = faults.GetOutputPort("healthy").Eval(ctx)[0]
            if dropped or k - d < 1:
                assert len(P) == 0 and healthy == 0.0
            else:
                np.testing.assert_allclose(P[:, 0], 0.1 * (k - d) if d else t, atol=1e-6)
                assert healthy == (0.0 if d else 1.0)
        seen["drop" if dropped or k - d < 1 else ("delay" if d else "on_time")] += 1
    assert min(seen.values()) >= 5


# -- the SPR observer -------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("policy", ["hold", "predict"])
def test_observer_under_30_percent_dropped_frames_flags_exactly_them_and_never_outputs_nan(policy):
    """30 % of 60 frames dropped: the observer is unhealthy exactly on the dropped frames, every estimate finite, the
    error grows by less than one frame's motion (5 mm) and stays under 15 mm; held frames repeat the estimate,
    predicted ones move it toward the last registration."""
    rng = np.random.default_rng(3)
    clouds, truth = _clouds(60, rng)
    X0 = _rope(0.0)
    base_X, base_h = _track(_params(), clouds, X0)
    assert base_h.all()
    faulted, flags = apply_camera_faults(clouds, CameraFaultConfig(drop_rate=0.3, seed=2))
    assert 10 <= flags["dropped"].sum() <= 30
    X, healthy = _track(_params(missing_frame=policy), faulted, X0)
    np.testing.assert_array_equal(~healthy, flags["dropped"])
    assert np.all(np.isfinite(X))
    e_fault = np.linalg.norm(X - truth, axis=2).mean()
    e_base = np.linalg.norm(base_X - truth, axis=2).mean()
    assert e_fault < 0.015 and e_fault - e_base < 0.005  # less than one frame of the rope's motion (5 mm)
    i = np.flatnonzero(flags["dropped"][1:] & ~flags["dropped"][:-1])[0] + 1  # a dropped frame after a registered one
    if policy == "hold":
        np.testing.assert_array_equal(X[i], X[i - 1])
    else:
        assert np.linalg.norm(X[i] - X[i - 1], axis=1).max() > 1e-5


def test_observer_default_is_the_observer_of_before_bit_for_bit():
    """Default parameters (``missing_frame = "hold"``) on frames with empty and too-small clouds: the estimates,
    velocities and σ² of the observer before the camera faults (the repository's history), bit for bit."""
    before = _module_before("leafsystems/deformable/observer.py", "observer_before_camera_faults")
    if before is None:
        pytest.skip(f"commit {BEFORE_FAULTS} is not in this clone's history")
    rng = np.random.default_rng(5)
    clouds, _ = _clouds(25, rng)
    clouds[4], clouds[11], clouds[12] = np.zeros((0, 3)), clouds[11][:5], np.zeros((0, 3))
    X0 = _rope(0.0)
    new = ObserverState(X0.copy(), np.zeros_like(X0), 1e-4)
    old = before.ObserverState(X0.copy(), np.zeros_like(X0), 1e-4)
    p_new = _params()
    p_old = before.ObserverParams(rope=before.VirtualRopeParams(table_height=0.0))
    for Y in clouds:
        new, i_new = observer_step(new, Y, p_new)
        old, i_old = before.observer_step(old, Y, p_old)
        np.testing.assert_array_equal(new.X, old.X)
        np.testing.assert_array_equal(new.V, old.V)
        assert new.sigma2 == old.sigma2 and i_new.healthy == i_old.healthy


def test_spr_observer_system_behind_camera_faults_flags_dropped_frames_and_stays_finite():
    """SprObserver (predicting) behind CameraFaults in a diagram, 30 % of 30 frames dropped: its ``healthy`` port is 0
    exactly after the dropped frames' events, its estimate finite throughout."""
    from leafsystems.deformable.observer_system import SprObserver

    class _Rope(LeafSystem):
        def __init__(self):
            super().__init__()
            self._rng = np.random.default_rng(0)
            self.DeclareAbstractOutputPort("point_cloud", lambda: AbstractValue.Make(PointCloud()), self._calc)

        def _calc(self, context, output):
            X = _rope(context.get_time())
            output.set_value(to_point_cloud(np.repeat(X, 6, axis=0) + self._rng.normal(0, 0.002, (6 * len(X), 3))))

    cfg = CameraFaultConfig(drop_rate=0.3, seed=7)
    b = DiagramBuilder()
    src = b.AddSystem(_Rope())
    faults = b.AddSystem(CameraFaults(cfg, 0.1))
    obs = b.AddSystem(SprObserver(_rope(0.0), _params(missing_frame="predict")))
    b.Connect(src.get_output_port(), faults.GetInputPort("point_cloud"))
    b.Connect(faults.GetOutputPort("point_cloud"), obs.GetInputPort("point_cloud"))
    sim = Simulator(b.Build())
    octx = obs.GetMyContextFromRoot(sim.get_context())
    healthy = []
    for k in range(1, 31):
        sim.AdvanceTo(0.1 * k + 0.01)  # after frame k's event
        healthy.append(obs.GetOutputPort("healthy").Eval(octx)[0])
        X = obs.GetOutputPort("node_positions").Eval(octx).reshape(-1, 3)
        assert np.all(np.isfinite(X))
    dropped, _ = frame_faults(cfg, range(1, 31))
    assert 4 <= dropped.sum() <= 16
    np.testing.assert_array_equal(np.array(healthy) == 0.0, dropped)
    assert np.linalg.norm(X - _rope(3.0), axis=1).mean() < 0.015  # the estimate of frame 30 (t = 3 s)


def test_rope_tracking_fault_block_on_synthetic_frames():
    """``scenarios.rope_tracking``'s fault runs on synthetic frames (30 % dropped, 3 draws): per-draw counts as the
    fault model draws them, no non-finite estimate, the flags exactly on the missing frames, and errors and ratios
    that are those of the observer runs themselves."""
    import scenarios.rope_tracking as rt

    rng = np.random.default_rng(8)
    clouds, truth = _clouds(40, rng)
    frames = {c: [(Y, np.zeros(3)) for Y in clouds] for c in rt.CONDITIONS}
    params = _params()
    no_fault = {c: 1e3 * float(np.linalg.norm(_track(params, clouds, _rope(0.0))[0] - truth, axis=2).mean())
                for c in rt.CONDITIONS}
    cfg = replace(rt.RopeTrackingConfig(), camera_faults=CameraFaultConfig(drop_rate=0.3, seed=11), fault_draws=3)
    out = rt._fault_runs(cfg, frames, params, {"truth": truth}, no_fault, None, first=lambda faulted: _rope(0.0))
    assert out["dropped_frames"] == [int(frame_faults(replace(cfg.camera_faults, seed=11 + i), range(1, 41))[0].sum())
                                     for i in range(3)]
    assert out["nan_estimate_frames"] == 0 and out["unhealthy_exactly_on_missing_frames"]
    e = []
    for i in range(3):  # the draws recomputed
        faulted, _ = apply_camera_faults(clouds, replace(cfg.camera_faults, seed=11 + i))
        X = _track(_params(missing_frame="predict"), faulted, _rope(0.0))[0]
        e.append(1e3 * np.linalg.norm(X - truth, axis=2).mean())
    assert out["mean_tracking_error_mm"]["clean"] == round(float(np.mean(e)), 2)
    assert out["max_tracking_error_mm"]["clean"] == round(float(np.max(e)), 2)
    assert out["error_ratio"]["clean"] == round(float(np.mean(e)) / no_fault["clean"], 3)
    assert out["survived"] == 12 and out["runs"] == 12 and out["error_ratio"]["clean"] >= 1.0


def test_rope_cell_refuses_a_non_finite_trajectory_before_moving():
    """RopeCell.execute on a trajectory with a NaN pose (e.g. warped from a broken estimate) returns at once, counts
    it and moves nothing (the stand-in cell has no simulator: any motion would raise)."""
    from types import SimpleNamespace

    from diagrams.rope_cell import RopeCell
    from leafsystems.deformable.task_planner import DualArmTrajectory

    cell = SimpleNamespace(world=SimpleNamespace(arms=["fanuc_left", "fanuc_right"]),
                           faults={"refused_trajectories": 0})
    X = np.tile(np.eye(4), (5, 1, 1))
    bad = X.copy()
    bad[2, 0, 3] = np.nan
    out = RopeCell.execute(cell, DualArmTrajectory(np.arange(5.0), X, bad))
    assert out["refused"] and out["grasped"] == {"fanuc_left": None, "fanuc_right": None}
    out = RopeCell.execute(cell, DualArmTrajectory(np.array([0.0, np.inf, 2, 3, 4]), X, X))
    assert out["refused"] and cell.faults["refused_trajectories"] == 2
    with pytest.raises(AttributeError):  # a finite one goes on to move the arms
        RopeCell.execute(cell, DualArmTrajectory(np.arange(5.0), X, X))


# -- grasping capture -------------------------------------------------------------------------------------------------

def test_grasping_capture_waits_for_a_dropped_camera_and_fuses_what_arrived():
    """A camera whose frame is dropped is read at its next frame; a camera that never delivers within
    ``capture_frames`` leaves the other's cloud alone; delays are refused; off, the capture is the cell's cloud."""
    from diagrams.grasping_cell import GraspingCell, GraspingCellConfig
    from leafsystems.grasping.segmentation import fuse_clouds
    from models.objects import rest_pose, source_object

    spec = source_object("wrench")
    plain = GraspingCell(GraspingCellConfig(), spec, robot=False)
    plain.place_object(rest_pose([0.6, 0.0], 0.4, 0.0, 0.0))
    plain.capture_background()
    P0, info0 = plain.capture()
    np.testing.assert_array_equal(P0, plain.cloud())
    assert info0 == {"frames": 1, "dropped": 0, "cameras": 2} and len(P0) > 500
    # a seed whose first frame (t = 0 s: frame 0) drops camera 0 and not camera 1, and whose next frame drops neither
    period = GraspingCellConfig().camera_period
    fc = next(c for c in (CameraFaultConfig(drop_rate=0.5, seed=s) for s in range(200))
              if frame_fault(c, 0, 0)[0] and not frame_fault(c, 0, 1)[0]
              and not frame_fault(c, 1, 0)[0] and not frame_fault(c, 1, 1)[0])
    cell = GraspingCell(GraspingCellConfig(camera_faults=fc), spec, robot=False)
    cell.place_object(rest_pose([0.6, 0.0], 0.4, 0.0, 0.0))
    cell.capture_background()
    assert len(cell.cloud()) < len(P0)  # the fused cloud of the dropped frame: camera 1's alone
    P, info = cell.capture()
    assert info == {"frames": 2, "dropped": 1, "cameras": 2}
    assert cell.now() == pytest.approx(period)
    assert abs(len(P) - len(P0)) < 0.02 * len(P0)  # both cameras again (the object at rest, one frame later)
    # camera 0 dropped in all capture_frames frames: camera 1's cloud alone
    fc = next(c for c in (CameraFaultConfig(drop_rate=0.9, seed=s) for s in range(2000))
              if all(frame_fault(c, k, 0)[0] for k in range(3)) and not frame_fault(c, 0, 1)[0])
    cell = GraspingCell(GraspingCellConfig(camera_faults=fc), spec, robot=False)
    cell.place_object(rest_pose([0.6, 0.0], 0.4, 0.0, 0.0))
    cell.capture_background()
    P, info = cell.capture()
    assert info["cameras"] == 1 and info["dropped"] == 3 and info["frames"] == 3
    points_1 = plain.station.GetSubsystemByName("camera_1.points")  # camera 1's cloud in the same scene at t = 0
    own = points_1.point_cloud_output_port().Eval(points_1.GetMyContextFromRoot(plain.root)).xyzs().T
    seg = cell.cfg.segmentation
    np.testing.assert_array_equal(P, fuse_clouds([own], seg.workspace_lo, seg.workspace_hi))
    assert 0 < len(P) < len(P0)
    with pytest.raises(ValueError, match="delay_frames"):
        GraspingCell(GraspingCellConfig(camera_faults=CameraFaultConfig(delay_frames=1)), spec, robot=False)


# -- the path planner -------------------------------------------------------------------------------------------------

_WORLD = {}


def _planning_problem():
    """Scene A's world, q_0, a goal q_f (the end of a path solved once) and the linear guess, built once."""
    if not _WORLD:
        import scenarios.path_replanning as pr
        from diagrams.planning_world import make_planning_world
        from leafsystems.replanning.planner import linear_guess

        cfg = pr.PathReplanningConfig()
        world = make_planning_world(cfg.scene_a.bars())
        qf, ok = pr._goal(world, cfg.scene_a, cfg)
        assert ok
        q0 = np.radians(cfg.q_start_deg)
        _WORLD.update(world=world, q0=q0, qf=qf, guess=linear_guess(q0, qf, cfg.planner), config=cfg.planner)
    return _WORLD


def test_planner_with_every_solve_failing_holds_at_the_start_and_never_returns_the_path():
    """``solve_failure_rate`` 1: each attempt reports an injected failure, and plan_verified returns a hold at q_0
    (every control point q_0), not the (possibly good) path SNOPT found; at 0 the same attempt is executed."""
    from leafsystems.replanning.planner import PathPlanner

    w = _planning_problem()
    q0, qf = w["q0"], w["qf"]
    failing = PathPlanner(w["world"], replace(w["config"], solve_failure_rate=1.0), fault_key=(3,))
    v = failing.plan_verified(q0, qf, [("linear", w["guess"], {}), ("again", w["guess"], {})])
    assert v.held and v.source == "hold" and not v.healthy and len(v.attempts) == 2
    assert all(r.injected_failure and not r.success and not r.verified for _, r in v.attempts)
    cp = np.array([c.ravel() for c in v.trajectory.control_points()])
    np.testing.assert_array_equal(cp, np.tile(q0, (len(cp), 1)))
    sound = PathPlanner(w["world"], w["config"]).plan_verified(q0, qf, [("linear", w["guess"], {})])
    assert sound.source == "linear" and sound.healthy and not sound.held
    assert sound.attempts[0][1].verified and not sound.attempts[0][1].injected_failure
    end = sound.trajectory.value(sound.trajectory.end_time()).ravel()
    np.testing.assert_allclose(end, qf, atol=1e-4)
    with pytest.raises(ValueError, match="solve_failure_rate"):
        PathPlanner(w["world"], replace(w["config"], solve_failure_rate=1.5))


def test_plan_verified_skips_a_nan_or_penetrating_success_and_falls_back():
    """A solver 'success' with a NaN control point or a penetration is not executed: the next attempt's verified
    path is, and with none a hold."""
    from leafsystems.replanning.planner import PathPlanner, PlanResult, linear_guess

    w = _planning_problem()
    q0, qf, pc = w["q0"], w["qf"], w["config"]
    good = linear_guess(q0, qf, pc)
    nan_path = linear_guess(q0, np.full_like(qf, np.nan), pc)
    planner = PathPlanner(w["world"], pc)
    canned = {"nan": PlanResult(True, 0.0, nan_path, 0.02), "through": PlanResult(True, 0.0, good, -0.004),
              "good": PlanResult(True, 0.0, good, 0.02)}
    planner.plan = lambda q0_, qf_, guess, **kw: canned[guess]  # each attempt's "guess" names its canned result
    v = planner.plan_verified(q0, qf, [("a", "nan", {}), ("b", "through", {}), ("c", "good", {})])
    assert v.source == "c" and not v.held and not v.healthy and [n for n, _ in v.attempts] == ["a", "b", "c"]
    v = planner.plan_verified(q0, qf, [("a", "nan", {}), ("b", "through", {})])
    assert v.held and np.all(np.isfinite([c.ravel() for c in v.trajectory.control_points()]))


def test_planner_failure_draws_are_seeded_and_off_by_default():
    """At rate 0.5 the injected failures over 40 draws come from (seed, key): equal for equal keys, different for
    another key; at 0 the planner has no generator (nothing drawn)."""
    from leafsystems.replanning.planner import PathPlanner

    w = _planning_problem()
    mk = lambda key: PathPlanner(w["world"], replace(w["config"], solve_failure_rate=0.5), fault_key=key)  # noqa
    a, b, c = mk((1, 2)), mk((1, 2)), mk((1, 3))
    da, db, dc = (p._fault_rng.random(40) < 0.5 for p in (a, b, c))
    np.testing.assert_array_equal(da, db)
    assert not np.array_equal(da, dc) and 8 < da.sum() < 32
    assert PathPlanner(w["world"], w["config"])._fault_rng is None


# -- config plumbing --------------------------------------------------------------------------------------------------

def test_scenario_yamls_turn_the_camera_and_solver_faults_on():
    from scenarios._common import load_config
    from scenarios.grasping import GraspingConfig
    from scenarios.path_replanning import PathReplanningConfig
    from scenarios.rope_manipulation import RopeManipulationConfig
    from scenarios.rope_tracking import RopeTrackingConfig

    d = ROOT / "scenarios"
    assert load_config(RopeTrackingConfig, "rope_tracking",
                       str(d / "rope_tracking_frame_drop.yaml")).camera_faults.drop_rate == 0.1
    late = load_config(RopeTrackingConfig, "rope_tracking", str(d / "rope_tracking_frame_delay.yaml")).camera_faults
    assert late.delay_frames == 1 and late.delay_rate == 0.1 and late.drop_rate == 0.1
    assert load_config(RopeManipulationConfig, "rope_manipulation",
                       str(d / "rope_manipulation_frame_drop.yaml")).camera_faults.drop_rate == 0.1
    g = load_config(GraspingConfig, "grasping", str(d / "grasping_frame_drop.yaml"))
    assert g.cell.camera_faults.drop_rate == 0.1 and g.cell.capture_frames == 3 and g.trials == 20
    p = load_config(PathReplanningConfig, "path_replanning", str(d / "path_replanning_solver_failure.yaml"))
    assert p.planner.solve_failure_rate == 0.1 and p.planner.control_points == 12
    for cfg in (RopeTrackingConfig().camera_faults, RopeManipulationConfig().camera_faults,
                GraspingConfig().cell.camera_faults):
        assert not cfg.enabled
    assert PathReplanningConfig().planner.solve_failure_rate == 0.0
