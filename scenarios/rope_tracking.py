"""Rope tracking from a simulated depth camera (dissertation Sec. 6.4, Figs. 6.7, 6.11, 6.12, Tables 6.1, 6.2).

A 1 m rope of 50 capsules (:mod:`models.rope`) lies on a table; its end is pulled by a PD-driven handle along a
path of straight segments: sideways (a bend), forward (a hook), lifted 6 cm, carried across the rope's own body and
lowered onto its far side — a self-crossing, the end strand lying on the body from t ≈ 9 s to the end (16 s) — and
dragged along it.  A depth camera 1 m above the table (VTK, 640×480, 45° vertical field of view, 10 Hz) sees it;
:mod:`leafsystems.deformable.perception` segments the rope by the label image and down-samples it (12 mm voxels, ~170
points).  Ground truth: the link centres (Fig. 6.11's markers).  :func:`models.rope_shapes.self_crossings` finds the
frames in which the true rope crosses itself seen from above; ``summary`` splits the ``spr`` observer's error over
them.

The rope is the limp one of the manipulation scenarios, 0.005 N·m/rad per joint (EI = 1e-4 N·m²), not Sec. 6.4's
0.5 (``docs/derivations/rope_bending.md``: that is the estimator's virtual rope, a springy rod), with which no
crossing formed (``docs/notes/deformable.md``).  The earlier sequence (0.5, the end lifted 25 cm, carried over the
body and dragged; no crossing) is ``scenarios/rope_tracking_lift.yaml``.

``sequence: overhand`` (``scenarios/rope_tracking_knot.yaml``, Fig. 6.9's tracking through a knot): no driven end;
three point hands (:class:`diagrams.rope_tracking_rig.PointHandles`, a person's fingers) tie an overhand knot in the
same limp 1 m rope (:class:`diagrams.rope_tracking_rig.OverhandScript`: a loop laid across the rope, the loop's
near strand lifted 5 cm, the end threaded under it and out over the far side, the end pulled 15 cm with link 0
held), so that at each crossing the top strand hides the bottom one and the strands touch; the run ends with the
script (22 s).  ``summary.knot`` gives the knot type (Alexander polynomial, :mod:`leafsystems.deformable.knots`) of
the true rope's last frame and of each condition's last ``spr`` estimate.  ``self_contact`` gives every observer's
virtual rope self-contact (:class:`leafsystems.deformable.observer.VirtualRopeParams`); ``reacquire`` (on by
default, every observer) re-routes a hidden end onto a strand of the cloud that no node explains
(:func:`leafsystems.deformable.observer.reacquire_end`: the end re-emerging beyond an occluder or from under the
rope's own strand); ``outlier_radius`` (16 mm by default, every observer) drops the cloud's points with fewer than
``outlier_neighbors`` others that close before anything else (:func:`leafsystems.deformable.observer.
remove_isolated_points`; 0 keeps every point).

The simulation runs once, with the SPR observer (:class:`leafsystems.deformable.observer_system.SprObserver`) in the
diagram on the clean cloud; every frame's segmented full-resolution points and the ground truth are kept.  Every
observer then runs on every condition from the same frames (:func:`frame_cloud`, the same functions as
``RopeCloud``: occlusion on the segmented pixels, voxel down-sampling, noise, outliers; frame k draws from
rng([seed, k])):

* conditions: ``clean``; ``noise`` (σ = 3 mm); ``outliers`` (50 % of the points, uniform in the cloud's box grown
  by 20 %); ``occlusion`` (30 % of the rope's pixels removed around a fixed point, (0.15, 0) m);
* observers: ``spr`` (SPR + end prior told the camera's blind set (image border, occluder) + refinement: the
  project's observer), ``spr_blind`` (the same, end prior without the blind set), ``spr_end`` (no refinement),
  ``spr_refine`` (SPR + refinement: the dissertation's Algorithm 1), ``spr_plain`` (frame-to-frame SPR only);
  ``cpd``, ``cpd_refine``, ``cpd_plain`` likewise with pycpd's CPD (same β, λ, μ, iterations and warm start).

Error: per frame the mean over nodes of |x̃_n − p_n| against the link centres, averaged over frames.  The camera
sees the top surface (above the centre line); the virtual rope's weight sags m g / K_P = 3 mm.
Timing: SPR vs CPD registration (8 EM iterations, warm-started, one BLAS thread) for 50 nodes and 100/200/500/1000
points drawn from one frame's segmented pixels (Table 6.1); each observer component and the perception stages
(Table 6.2).

Camera faults (``camera_faults``, :class:`leafsystems.sensing.camera_faults.CameraFaultConfig`, off by default; off,
nothing below runs and the results are those without it): frames dropped (an empty cloud) or delayed (frame k − d's
cloud at frame k), drawn per frame from the config's seed (:func:`apply_camera_faults`), on every condition's
frames.  The ``spr`` observer then runs once more per condition on the faulted frames of each of ``fault_draws``
fault seeds, with a missed frame held and with it predicted by the virtual rope (``ObserverParams.missing_frame``;
``missing_frame`` picks the one reported as ``faults.mean_tracking_error_mm``); ``summary.faults`` gives the
dropped / delayed frame counts per draw, the errors with (mean and largest over the draws) and without the faults and their
ratios, the frames whose estimate is not finite (none expected), whether the observer flagged itself unhealthy
exactly on the frames without a cloud, and ``survived``: the (draw, condition) runs whose error under the faults
meets the 15 mm target.  ``scenarios/rope_tracking_frame_drop.yaml``: 10 % dropped frames.

Success measure (``summary.targets_met``): the ``spr`` observer's mean error ≤ 15 mm in every condition, a
registration of 200 points ≤ 2 ms, an observer step ≤ 20 ms.  Writes ``results.json`` (``summary``:
``mean_tracking_error_mm`` per condition (the ``spr`` observer's), ``crossing_frames``,
``mean_tracking_error_mm_crossing`` / ``_no_crossing``, ``registration_ms`` per cloud size, ``observer_step_ms``,
``targets_met``; beside it every observer's errors, per-node errors, timings and the simulation's figures),
``configurations.png`` (six frames: cloud, truth, estimate), ``tracking_error.png`` (per-node and per-observer
errors) and ``replay.html`` (the run, with the last cloud and estimate; the camera on the table).  Measured
figures: ``docs/results.md``.
"""

import math
import time
from dataclasses import dataclass, field, replace

import numpy as np
from threadpoolctl import threadpool_limits

from diagrams.rope_tracking_rig import OverhandScript, make_rope_tracking_rig
from leafsystems.deformable.knots import knot_type
from models.rope_shapes import self_crossings
from leafsystems.deformable.initialization import initial_nodes, min_points
from leafsystems.deformable.observer import (ObserverParams, ObserverState, VirtualRopeParams, observer_step,
                                             register_nodes)
from leafsystems.deformable.perception import (CloudCorruption, PerceptionConfig, corrupt, hidden_test, occlude,
                                               segment_depth, voxel_down_sample)
from leafsystems.sensing.camera_faults import CameraFaultConfig, apply_camera_faults
from models.rope import RopeSpec
from scenarios._common import ScenarioContext, frame_camera, save_figure, scenario_main

DESCRIPTION = "Rope tracking from a simulated depth camera (Sec. 6.4): SPR/CPD observers, refinement, end prior"

CONDITIONS = ("clean", "noise", "outliers", "occlusion")
SEQUENCES = ("drag", "overhand")
TABLE_CENTRE = (0.0, 0.0, 0.0)  # the rig's table top (diagrams.rope_tracking_rig): the replay camera's target


@dataclass
class RopeTrackingConfig:
    """The experiment.  ``waypoint_*``: the handle's path (s, m, world); ``quick_duration`` (s) cuts it under
    ``--quick``."""

    # the handle's path (linear between waypoints): 0-3 s sideways (a bend), 3-6 s forward (a hook), 6-7 s lift the
    # end 6 cm, 7-9.5 s across the rope's own body, 9.5-11 s lower it onto the far side (a self-crossing: the end
    # strand lies on the body from t = 9 s on), 11-14 s drag it along, 14-16 s rest
    waypoint_t: list[float] = field(default_factory=lambda: [0.0, 3.0, 6.0, 7.0, 9.5, 11.0, 14.0, 16.0])
    waypoint_x: list[float] = field(default_factory=lambda: [-0.50, -0.40, -0.10, -0.10, -0.05, -0.05, 0.05, 0.05])
    waypoint_y: list[float] = field(default_factory=lambda: [0.00, 0.18, 0.20, 0.20, -0.15, -0.15, -0.20, -0.20])
    waypoint_z: list[float] = field(default_factory=lambda: [0.006, 0.006, 0.006, 0.06, 0.06, 0.006, 0.006, 0.006])
    quick_duration: float = 4.0
    # "drag": the end handle along the waypoints; "overhand": three hands tie a knot (OverhandScript; the
    # waypoints give only the rope's start, row 0; the run ends with the script)
    sequence: str = "drag"
    overhand: OverhandScript = field(default_factory=OverhandScript)
    time_step: float = 1e-3
    n_links: int = 50
    # N·m/rad per joint: the limp rope of the manipulation scenarios (module docstring; Sec. 6.4's 0.5 is a rod
    # that did not cross itself: docs/notes/deformable.md)
    bending_stiffness: float = 0.005
    noise_std: float = 0.003
    outlier_ratio: float = 0.5
    # m: a fixed cylinder (the observer is told it, as a robot knows its own arm) hiding the rope within this of
    # occlusion_center (the share of the rope's points it hides: summary.occlusion_hidden_fraction)
    occlusion_radius: float = 0.15
    occlusion_center: list[float] = field(default_factory=lambda: [0.15, 0.0])
    voxel_size: float = 0.012
    em_iterations: int = 8
    self_contact: bool = False  # every observer's virtual rope keeps its strands apart (VirtualRopeParams)
    reacquire: bool = True  # every observer re-routes a hidden end onto a strand no node explains (ObserverParams)
    # m: every observer drops cloud points with fewer than outlier_neighbors others this close (0: keeps them all;
    # ObserverParams.outlier_radius, docs/notes/deformable.md)
    outlier_radius: float = 0.016
    outlier_neighbors: int = 1
    timing_sizes: list[int] = field(default_factory=lambda: [100, 200, 500, 1000])
    timing_repeats: int = 30
    six_configurations: int = 6
    camera_faults: CameraFaultConfig = field(default_factory=CameraFaultConfig)  # off by default
    missing_frame: str = "predict"  # the policy reported under faults: "hold" or "predict" (module docstring)
    fault_draws: int = 5  # fault seeds camera_faults.seed + 0 … fault_draws - 1, each on every condition


def _observers(cfg: RopeTrackingConfig, table_height: float) -> dict[str, tuple[ObserverParams, bool]]:
    """name -> (params, whether the end prior gets the camera's blind set)."""
    base = ObserverParams(rope=VirtualRopeParams(table_height=table_height, self_contact=cfg.self_contact),
                          reacquire=cfg.reacquire, outlier_radius=cfg.outlier_radius,
                          outlier_neighbors=cfg.outlier_neighbors)
    base = replace(base, spr=replace(base.spr, max_iter=cfg.em_iterations))
    out = {}
    for method in ("spr", "cpd"):
        out[method] = (replace(base, method=method), True)
        out[f"{method}_refine"] = (replace(base, method=method, end_prior=False), False)
        out[f"{method}_plain"] = (replace(base, method=method, end_prior=False, refine=False), False)
    out["spr_blind"] = (base, False)
    out["spr_end"] = (replace(base, refine=False), True)
    return out


def _corruption(cfg: RopeTrackingConfig, condition: str, seed: int) -> CloudCorruption:
    return CloudCorruption(
        noise_std=cfg.noise_std if condition == "noise" else 0.0,
        outlier_ratio=cfg.outlier_ratio if condition == "outliers" else 0.0,
        occlusion_radius=cfg.occlusion_radius if condition == "occlusion" else 0.0,
        occlusion_center=list(cfg.occlusion_center), seed=seed)


def frame_cloud(raw: np.ndarray, k: int, corruption: CloudCorruption, voxel_size: float
                ) -> tuple[np.ndarray, np.ndarray]:
    """Frame k's cloud (M, 3) and occluder (3,) from its segmented pixels, as :meth:`RopeCloud.cloud_array`."""
    rng = np.random.default_rng([corruption.seed, k])
    P, occluder, _ = occlude(raw, corruption)
    return corrupt(voxel_down_sample(P, voxel_size), rng, corruption), occluder


def simulate(cfg: RopeTrackingConfig, duration: float, seed: int, meshcat=None) -> dict:
    """Runs the rope, camera and in-diagram SPR observer; returns per-frame raw clouds, truth, estimates, timings.
    ``sequence`` "drag": the end handle's waypoint path for ``duration`` s; "overhand": the three hands of
    :class:`diagrams.rope_tracking_rig.OverhandScript` tie a knot, the run ending with the script (or at ``duration``
    if that is shorter: ``--quick``)."""
    from pydrake.systems.analysis import Simulator

    from models.rope import straight_rope_pose

    if cfg.sequence not in SEQUENCES:
        raise ValueError(f"sequence must be one of {SEQUENCES}, got {cfg.sequence!r}")
    W = np.stack([cfg.waypoint_t, cfg.waypoint_x, cfg.waypoint_y, cfg.waypoint_z], axis=1).astype(float)
    if W.shape[0] < 2 or np.any(np.diff(W[:, 0]) <= 0):
        raise ValueError("waypoint_t must hold >= 2 increasing times, and waypoint_x/y/z as many values")
    pcfg = PerceptionConfig(voxel_size=cfg.voxel_size, corruption=CloudCorruption(seed=seed))
    params = _observers(cfg, 0.0)["spr"][0]
    tying = cfg.sequence == "overhand"
    rig = make_rope_tracking_rig(W, cfg.time_step, cfg.n_links, cfg.bending_stiffness, pcfg, params, meshcat,
                                 point_handles=3 if tying else 0)
    diagram, plant, rope, sensor, observer = rig.diagram, rig.plant, rig.rope, rig.sensor, rig.observer
    sim = Simulator(diagram)
    ctx = sim.get_context()
    pc = plant.GetMyContextFromRoot(ctx)
    mpc = plant.GetMyMutableContextFromRoot(sim.get_mutable_context())
    straight_rope_pose(plant, mpc, rope, [W[0, 1], W[0, 2], rope.spec.radius + 0.001])
    if tying:
        rig.handles.reset(mpc)
    sens_ctx = sensor.GetMyContextFromRoot(ctx)
    obs_ctx = observer.GetMyContextFromRoot(ctx)
    # the online observer's first estimate from the camera's first cloud, not from the known start pose
    Y0 = rig.cloud.cloud_array(rig.cloud.GetMyContextFromRoot(ctx))[0]
    x0 = initial_nodes(Y0, rope.spec.n_links, rope.spec.link_length, surface_offset=rope.spec.radius)
    observer.reset(observer.GetMyMutableContextFromRoot(sim.get_mutable_context()), x0)
    if meshcat is not None:
        meshcat.StartRecording(frames_per_second=10.0)
    raw, truth, online, tension = [], [], [], []
    t_render, t_segment, t_sim = [], [], []
    labels = [int(body.index()) for body in rope.links]
    info, X_WC = pcfg.camera.info(), pcfg.camera.X_WC()
    limit = math.floor(duration / params.period + 1e-9) if math.isfinite(duration) else math.inf  # frames
    sim.Initialize()

    def capture(k: int) -> None:
        t0 = time.perf_counter()
        sim.AdvanceTo(k * params.period)
        t1 = time.perf_counter()
        depth = sensor.depth_image_32F_output_port().Eval(sens_ctx)
        label = sensor.label_image_output_port().Eval(sens_ctx)
        t2 = time.perf_counter()
        raw.append(segment_depth(depth.data, label.data, labels, info, X_WC))
        t3 = time.perf_counter()
        truth.append(rope.link_centres(plant, pc))
        # the observer's state holds frame k-1's estimate until its event at t = k · period is processed
        online.append(observer.GetOutputPort("node_positions").Eval(obs_ctx).reshape(-1, 3).copy())
        tension.append(float(rope.measure(plant, pc).tension.max()))
        t_sim.append(t1 - t0)
        t_render.append(t2 - t1)
        t_segment.append(t3 - t2)

    k = 0
    ends = cfg.overhand.moves(rig.handles, mpc, W[0, 1:]) if tying else iter([duration])
    for t_end in ends:  # each move runs to its end, frame by frame
        while k < limit and (k + 1) * params.period <= t_end + 1e-9:
            k += 1
            capture(k)
        if k >= limit:
            break
    frames = k
    if meshcat is not None:
        meshcat.StopRecording()
        meshcat.PublishRecording()
    for arr, name in ((truth, "truth"),):
        if not np.all(np.isfinite(np.asarray(arr))):
            raise RuntimeError(f"simulation produced non-finite {name}")
    return dict(raw=raw, truth=np.asarray(truth), online=np.asarray(online[1:]), x0=x0, frames=frames,
                period=params.period, sim_s=float(np.sum(t_sim)), render_ms=1e3 * np.median(t_render[1:]),
                segment_ms=1e3 * np.median(t_segment), max_tension=float(np.max(tension)),
                sim_rtf=frames * params.period / float(np.sum(t_sim)))


def first_estimate(clouds: list, cfg: RopeTrackingConfig) -> np.ndarray:
    """The observer's first estimate (N, 3) from the first delivered cloud of ``clouds`` ((Y, occluder) pairs) alone
    (:func:`leafsystems.deformable.initialization.initial_nodes`; node 0 the end with the smaller x, as the rope
    starts here along +x)."""
    spec = RopeSpec(n_links=cfg.n_links)
    Y = next((Y for Y, _ in clouds if len(Y) >= min_points(spec.n_links)), None)
    if Y is None:
        raise ValueError(f"clouds: no frame with the {min_points(spec.n_links)} points a first estimate needs")
    return initial_nodes(Y, spec.n_links, spec.link_length, surface_offset=spec.radius)


def track(params: ObserverParams, clouds: list, x0: np.ndarray, camera=None) -> dict:
    """Runs :func:`observer_step` over the frames (``clouds``: (Y, occluder) pairs; with ``camera`` the end prior
    gets :func:`hidden_test`); returns the estimates (F, N, 3) and per-component median times (ms)."""
    st = ObserverState(x0.copy(), np.zeros_like(x0), 1e-4)
    X, reg, prior, ref, step, healthy = [], [], [], [], [], []  # healthy: per frame, whether it was registered
    for Y, occ in clouds:
        t0 = time.perf_counter()
        st, info = observer_step(st, Y, params, None if camera is None else hidden_test(camera, occ))
        step.append(1e3 * (time.perf_counter() - t0))
        X.append(st.X)
        reg.append(info.registration_ms)
        prior.append(info.end_prior_ms)
        ref.append(info.refinement_ms)
        healthy.append(info.healthy)
    return dict(X=np.asarray(X), registration_ms=float(np.median(reg)), end_prior_ms=float(np.median(prior)),
                refinement_ms=float(np.median(ref)), step_ms=float(np.median(step)),
                healthy_fraction=float(np.mean(healthy)), healthy=np.asarray(healthy, bool))


def _fault_runs(cfg: RopeTrackingConfig, clouds: dict, params: ObserverParams, sim: dict, no_fault_mm: dict,
                camera, first=None) -> dict:
    """The ``spr`` observer on every condition's frames with ``cfg.camera_faults`` (module docstring), a missed
    frame held and predicted, for ``fault_draws`` fault seeds (``camera_faults.seed`` + i); returns
    ``summary.faults``: per condition the mean (``mean_tracking_error_mm``) and the largest error over the draws, their
    ratios to the error without faults, the frame counts per draw, and ``survived``: the (draw, condition) runs whose
    error meets the 15 mm target.  Each run starts from its first delivered cloud (:func:`first_estimate`;
    ``first``: another function of the faulted frames).
    """
    if cfg.missing_frame not in ("hold", "predict"):
        raise ValueError(f"missing_frame must be 'hold' or 'predict', got {cfg.missing_frame!r}")
    if not (isinstance(cfg.fault_draws, int) and cfg.fault_draws >= 1):
        raise ValueError(f"fault_draws must be an integer >= 1, got {cfg.fault_draws!r}")
    truth = sim["truth"]
    err = {p: {c: [] for c in CONDITIONS} for p in ("hold", "predict")}  # mm per draw (None: no finite frame)
    counts, nan_frames, flags_ok = {"dropped": [], "delayed": [], "missing": []}, 0, True
    for i in range(cfg.fault_draws):
        fc = replace(cfg.camera_faults, seed=cfg.camera_faults.seed + i)
        for c in CONDITIONS:
            faulted, flags = apply_camera_faults(clouds[c], fc)
            for policy in ("hold", "predict"):
                x0 = first_estimate(faulted, cfg) if first is None else first(faulted)
                r = track(replace(params, missing_frame=policy), faulted, x0, camera)
                finite = np.all(np.isfinite(r["X"]), axis=(1, 2))
                nan_frames += int(np.sum(~finite))
                # healthy is False exactly on the frames that deliver no cloud (every delivered cloud registers)
                flags_ok &= bool(np.array_equal(~r["healthy"], flags["missing"]))
                e = np.linalg.norm(r["X"][finite] - truth[finite], axis=2)
                err[policy][c].append(1e3 * float(e.mean()) if len(e) else None)
        counts["dropped"].append(int(flags["dropped"].sum()))
        counts["delayed"].append(int(np.sum(flags["delay"] > 0)))
        counts["missing"].append(int(flags["missing"].sum()))
    fc = cfg.camera_faults

    def mean(v):
        return None if None in v else round(float(np.mean(v)), 2)

    def worst(v):
        return None if None in v else round(float(np.max(v)), 2)

    chosen = err[cfg.missing_frame]
    return {
        "drop_rate": fc.drop_rate, "delay_frames": fc.delay_frames, "delay_rate": fc.delay_rate,
        "draws": cfg.fault_draws, "frames": int(len(truth)), "dropped_frames": counts["dropped"],
        "delayed_frames": counts["delayed"], "missing_frames": counts["missing"],
        "missing_frame": cfg.missing_frame,
        "mean_tracking_error_mm": {c: mean(chosen[c]) for c in CONDITIONS},
        "max_tracking_error_mm": {c: worst(chosen[c]) for c in CONDITIONS},
        "no_fault_mm": {c: round(no_fault_mm[c], 2) for c in CONDITIONS},
        "error_ratio": {c: None if mean(chosen[c]) is None else round(float(np.mean(chosen[c])) / no_fault_mm[c], 3)
                        for c in CONDITIONS},
        "worst_error_ratio": {c: None if worst(chosen[c]) is None else round(max(chosen[c]) / no_fault_mm[c], 3)
                              for c in CONDITIONS},
        "hold_mm": {c: mean(err["hold"][c]) for c in CONDITIONS},
        "predict_mm": {c: mean(err["predict"][c]) for c in CONDITIONS},
        "nan_estimate_frames": nan_frames,
        "unhealthy_exactly_on_missing_frames": flags_ok,
        "survived": int(sum(v is not None and v <= 15.0 for c in CONDITIONS for v in chosen[c])),
        "runs": cfg.fault_draws * len(CONDITIONS),
    }


def registration_timing(raw: np.ndarray, X: np.ndarray, sizes, repeats: int, em_iterations: int, seed: int) -> dict:
    """Median ms of one warm-started SPR / CPD registration of the nodes X onto M points of ``raw``."""
    rng = np.random.default_rng(seed)
    out = {}
    for M in sizes:
        Y = raw[rng.choice(len(raw), size=M, replace=len(raw) < M)]
        row = {}
        for method in ("spr", "cpd"):
            p = ObserverParams(method=method)
            p = replace(p, spr=replace(p.spr, max_iter=em_iterations))
            register_nodes(X, Y, 1e-5, p)  # warm-up
            ts = []
            for _ in range(repeats):
                t0 = time.perf_counter()
                register_nodes(X, Y, 1e-5, p)
                ts.append(time.perf_counter() - t0)
            row[method] = 1e3 * float(np.median(ts))
        row["cpd_over_spr"] = row["cpd"] / row["spr"]
        out[str(M)] = row
    return out


def _plots(ctx: ScenarioContext, sim: dict, errors: dict, per_node: dict, six: list) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, len(six), figsize=(3.2 * len(six), 3.0), squeeze=False)
    for a, k in zip(ax[0], six):
        T = sim["truth"][k]
        Y = voxel_down_sample(sim["raw"][k], 0.008)
        a.plot(Y[:, 0], Y[:, 1], ".", ms=2, color="0.6")
        a.plot(T[:, 0], T[:, 1], "-", color="k", lw=1, label="truth")
        a.plot(errors["_X"]["spr"]["clean"][k][:, 0], errors["_X"]["spr"]["clean"][k][:, 1], "o-", ms=2, lw=0.8,
               color="C3", label="spr")
        a.set_title(f"t = {(k + 1) * sim['period']:.1f} s")
        a.set_aspect("equal")
    ax[0][0].legend(fontsize=7)
    save_figure(fig, ctx, "configurations.png")

    fig, ax = plt.subplots(1, 2, figsize=(11, 3.6))
    for name in per_node:
        ax[0].plot(1e3 * np.asarray(per_node[name]["clean"]), label=name)
    ax[0].set_xlabel("node")
    ax[0].set_ylabel("mean error, clean (mm)")
    ax[0].set_yscale("log")
    ax[0].legend(fontsize=6, ncol=2)
    names = list(per_node)
    w = 0.8 / len(CONDITIONS)
    for j, c in enumerate(CONDITIONS):
        ax[1].bar(np.arange(len(names)) + j * w, [errors[n][c] for n in names], w, label=c)
    ax[1].set_xticks(np.arange(len(names)) + 0.4 - w / 2, names, rotation=45, fontsize=7)
    ax[1].set_ylabel("mean tracking error (mm)")
    ax[1].set_yscale("log")
    ax[1].axhline(15.0, color="k", lw=0.8, ls="--")
    ax[1].legend(fontsize=7)
    save_figure(fig, ctx, "tracking_error.png")


def run(cfg: RopeTrackingConfig, ctx: ScenarioContext) -> dict:
    duration = cfg.quick_duration if ctx.quick else (math.inf if cfg.sequence == "overhand"
                                                      else float(cfg.waypoint_t[-1]))
    meshcat = ctx.recording_meshcat()
    frame_camera(meshcat, TABLE_CENTRE, (0.0, -1.0, 0.9))
    with threadpool_limits(limits=1, user_api="blas"):
        sim = simulate(cfg, duration, ctx.seed, meshcat)
        F = sim["frames"]
        truth = sim["truth"]
        observers = _observers(cfg, 0.0)
        errors, per_node, timing, X_all = {}, {}, {}, {}
        clouds = {c: [frame_cloud(sim["raw"][k], k + 1, _corruption(cfg, c, ctx.seed), cfg.voxel_size)
                      for k in range(F)] for c in CONDITIONS}
        occ = _corruption(cfg, "occlusion", ctx.seed)
        hidden = [occlude(sim["raw"][k], occ)[2] / max(len(sim["raw"][k]), 1) for k in range(F)]
        camera = PerceptionConfig().camera
        for name, (p, sees_occluder) in observers.items():
            errors[name], per_node[name], X_all[name] = {}, {}, {}
            for c in CONDITIONS:
                r = track(p, clouds[c], first_estimate(clouds[c], cfg), camera if sees_occluder else None)
                e = np.linalg.norm(r["X"] - truth, axis=2)  # (F, N)
                errors[name][c] = 1e3 * float(e.mean())
                per_node[name][c] = e.mean(axis=0).tolist()
                X_all[name][c] = r["X"]
                if c == "clean":
                    timing[name] = {k: r[k] for k in ("registration_ms", "end_prior_ms", "refinement_ms", "step_ms")}
                timing.setdefault("healthy_fraction", {})[f"{name}/{c}"] = r["healthy_fraction"]
        faults = _fault_runs(cfg, clouds, observers["spr"][0], sim, errors["spr"], camera) \
            if cfg.camera_faults.enabled else None
        reg_timing = registration_timing(sim["raw"][F // 2], truth[F // 2], cfg.timing_sizes, cfg.timing_repeats,
                                         cfg.em_iterations, ctx.seed)
    # the in-diagram observer saw the same clean clouds: its estimates must equal the offline run's
    online_diff = float(np.abs(sim["online"] - X_all["spr"]["clean"][:-1]).max()) if F > 1 else 0.0
    six = [int(round(i)) for i in np.linspace(0, F - 1, cfg.six_configurations)]
    e_spr = np.linalg.norm(X_all["spr"]["clean"] - truth, axis=2)
    six_configs = [{"t_s": (k + 1) * sim["period"], "mean_mm": 1e3 * float(e_spr[k].mean()),
                    "std_mm": 1e3 * float(e_spr[k].std())} for k in six]
    errors["_X"] = X_all
    _plots(ctx, sim, errors, per_node, six)
    del errors["_X"]
    if meshcat is not None:
        from leafsystems.deformable.perception import to_point_cloud

        meshcat.SetObject("/cloud", to_point_cloud(clouds["clean"][-1][0]), 0.004)
        meshcat.SetLine("/estimate", X_all["spr"]["clean"][-1].T, 3.0)
    points = [len(cl[0]) for cl in clouds["clean"]]
    step = timing["spr"]
    crossing = np.array([len(self_crossings(T)) > 0 for T in truth])  # frames where the rope crosses itself

    def split_error(mask):
        if not np.any(mask):
            return None
        return {c: round(1e3 * float(np.linalg.norm(X_all["spr"][c][mask] - truth[mask], axis=2).mean()), 2)
                for c in CONDITIONS}

    summary = {
        "mean_tracking_error_mm": {c: round(errors["spr"][c], 2) for c in CONDITIONS},
        "crossing_frames": int(crossing.sum()),
        # the share of the rope's segmented points the fixed occluder hides, mean (min, max) over the frames
        "occlusion_hidden_fraction": [round(float(np.mean(hidden)), 3), round(float(np.min(hidden)), 3),
                                      round(float(np.max(hidden)), 3)],
        "mean_tracking_error_mm_crossing": split_error(crossing),
        "mean_tracking_error_mm_no_crossing": split_error(~crossing),
        "registration_ms": {k: round(v["spr"], 3) for k, v in reg_timing.items()},
        "observer_step_ms": round(step["step_ms"], 3),
        "targets_met": {
            "error_le_15mm_all_conditions": all(errors["spr"][c] <= 15.0 for c in CONDITIONS),
            "registration_200_le_2ms": reg_timing.get("200", {}).get("spr", math.inf) <= 2.0,
            "observer_step_le_20ms": step["step_ms"] <= 20.0,
        },
    }
    if faults is not None:
        summary["faults"] = faults
    if cfg.sequence == "overhand":
        # the knot the hands tied (the true rope's last frame) and the one each condition's estimate shows
        summary["knot"] = {"truth": knot_type(truth[-1])[0],
                           **{c: knot_type(X_all["spr"][c][-1])[0] for c in CONDITIONS}}
    return {
        "summary": summary,
        "errors_mm_by_observer": errors,
        "per_node_error_m": per_node,
        "six_configurations": six_configs,
        "registration_timing_ms": reg_timing,
        "component_ms": {**timing, "render_ms": sim["render_ms"], "segment_ms": sim["segment_ms"]},
        "cloud_points": {"median": float(np.median(points)), "min": int(np.min(points)), "max": int(np.max(points)),
                         "raw_median": float(np.median([len(r) for r in sim["raw"]]))},
        "online_vs_offline_max_m": online_diff,
        "simulation": {"frames": F, "duration_s": round(F * sim["period"], 3), "rtf": sim["sim_rtf"],
                       "max_tension_N": sim["max_tension"]},
    }


def main(argv=None):
    return scenario_main("rope_tracking", RopeTrackingConfig, run, DESCRIPTION, argv)


if __name__ == "__main__":
    main()
