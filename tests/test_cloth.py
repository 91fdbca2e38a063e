"""Cloth tracking (#17, Fig. 6.10): the T-shirt mesh, the mass-spring sheet, the z-buffer camera, the folding hands,
the cloth observer, and a quick run of the scenario."""
import math

import numpy as np
import pytest

from diagrams.cloth_rig import (
    CLOTH_LABEL,
    HAND_LABEL,
    FoldScript,
    FoldStep,
    default_fold_steps,
    render_depth,
)
from leafsystems.deformable.cloth_observer import (
    ClothObserverParams,
    cloth_observer_step,
    downsample_cloud,
    first_cloth_estimate,
    grasped_nodes,
    visible_nodes,
)
from leafsystems.deformable.observer import ObserverState
from leafsystems.deformable.perception import CameraConfig, segment_depth
from leafsystems.deformable.sheet import SheetParams, neighbour_pairs, sheet_step
from models.cloth import TShirtSpec, subdivision_matrix, tshirt_mesh

CAMERA = CameraConfig(position=[0.05, 0.0, 1.2])


def _strain(mesh, X):
    return float(np.max(np.abs(np.linalg.norm(X[mesh.stretch[:, 0]] - X[mesh.stretch[:, 1]], axis=1)
                               / mesh.stretch_rest - 1.0)))


def test_tshirt_mesh_covers_the_t_and_its_subdivision_interpolates_it():
    spec = TShirtSpec()
    mesh = tshirt_mesh(spec)
    assert mesh.n == 173 and len(mesh.triangles) == 288
    P = mesh.X0[mesh.triangles]
    area = 0.5 * np.abs(np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0])[:, 2]).sum()
    expected = 0.40 * 0.48 + 2 * 0.12 * 0.16  # the body rounded to whole 4 cm steps (12 rows: 0.48 m)
    assert area == pytest.approx(expected, rel=1e-9)
    assert mesh.node_mass * mesh.n == pytest.approx(spec.mass)
    np.testing.assert_allclose(np.linalg.norm(mesh.X0[mesh.stretch[:, 0]] - mesh.X0[mesh.stretch[:, 1]], axis=1),
                               mesh.stretch_rest)
    S = subdivision_matrix(mesh, 2)
    np.testing.assert_allclose(S.sum(axis=1), 1.0)
    assert np.all(S >= 0)
    assert S.shape[0] > 3 * mesh.n
    for n in range(mesh.n):  # every node is a row of its own
        assert np.any((S[:, n] == 1.0) & (S.sum(axis=1) == 1.0))
    D = S @ mesh.X0
    assert np.all(np.abs(D[:, 2]) < 1e-12)
    with pytest.raises(ValueError, match="levels"):
        subdivision_matrix(mesh, 0)
    with pytest.raises(ValueError, match="spacing"):
        tshirt_mesh(TShirtSpec(spacing=-0.01))


@pytest.mark.parametrize("solver,bound", [("jacobi", 0.30), ("gauss_seidel", 0.05)])
def test_sheet_settles_on_the_table_and_hangs_from_a_pinch(solver, bound):
    """Dropped from 5 cm it lies flat on the table, unstretched; hung by one corner lifted 15 cm in 1.5 s, its springs
    stretch under the hanging weight by less than ``bound`` (the Jacobi sweeps give, Gauss-Seidel barely)."""
    mesh = tshirt_mesh()
    p = SheetParams(solver=solver)
    ex = neighbour_pairs(mesh)
    x, v = mesh.X0 + [0.0, 0.0, 0.05], np.zeros_like(mesh.X0)
    for _ in range(10):
        x, v = sheet_step(x, v, mesh, p, 0.1, exclude=ex)
    np.testing.assert_allclose(x[:, 2], 0.5 * p.thickness, atol=1e-9)
    assert _strain(mesh, x) < 0.01
    corner = int(np.argmin(mesh.X0[:, 0] + mesh.X0[:, 1]))  # the hem's left corner, lifted 15 cm in 1.5 s
    start = x[corner].copy()
    for k in range(25):
        def lift(tau, k=k):
            return (start + [0.0, 0.0, min(0.1 * (0.1 * k + tau), 0.15)])[None]
        x, v = sheet_step(x, v, mesh, p, 0.1, pinned=[corner], exclude=ex, pinned_positions=lift)
    np.testing.assert_allclose(x[corner], start + [0.0, 0.0, 0.15])
    assert _strain(mesh, x) < bound
    assert np.sum(x[:, 2] > 0.05) >= 5  # the corner lifts the cloth next to it
    with pytest.raises(ValueError, match="shape"):
        sheet_step(x[:10], v[:10], mesh, p, 0.1)
    with pytest.raises(ValueError, match="dt"):
        sheet_step(x, v, mesh, p, 0.0)
    with pytest.raises(ValueError, match="friction"):
        SheetParams(friction=1.5).validate()


def test_a_folded_sleeve_rests_on_the_body_apart_from_it():
    """The left sleeve's outer corners carried over the shoulder line and let go: the sleeve lies over the body, every
    node pair that is not a mesh neighbour at least 0.9 collision distances apart (the layers do not pass through)."""
    mesh = tshirt_mesh()
    p = SheetParams()
    ex = neighbour_pairs(mesh)
    x, v = mesh.X0 + [0.0, 0.0, 0.5 * p.thickness], np.zeros_like(mesh.X0)
    tips = np.nonzero(np.isclose(mesh.X0[:, 0], mesh.X0[:, 0].min()))[0]
    p0 = x[tips].copy()
    p1 = p0.copy()
    p1[:, 0] = 2 * (-0.2) - p0[:, 0]
    for k in range(30):
        def pos(tau, k=k):
            s = min((0.1 * k + tau) / 3.0, 1.0)
            return p0 + s * (p1 - p0) + [0.0, 0.0, 0.06 * math.sin(math.pi * s)]
        x, v = sheet_step(x, v, mesh, p, 0.1, pinned=tips, pinned_positions=pos, exclude=ex)
    for _ in range(10):
        x, v = sheet_step(x, v, mesh, p, 0.1, exclude=ex)
    assert np.all(x[tips, 0] > -0.2)  # the sleeve's end is over the body
    assert np.all(x[tips, 2] > 0.5 * p.thickness + 0.01)  # on top of it, not in the table
    from scipy.spatial import cKDTree

    close = cKDTree(x).query_pairs(0.9 * p.collision_distance)
    assert not [pair for pair in close if pair not in ex]


def test_render_depth_sees_a_square_at_its_depth_and_a_sphere_in_front_of_it():
    X = np.array([[-0.1, -0.1, 0.0], [0.1, -0.1, 0.0], [0.1, 0.1, 0.0], [-0.1, 0.1, 0.0]])
    tri = np.array([[0, 1, 2], [0, 2, 3]])
    depth, label = render_depth(CAMERA, X, tri)
    seen = label == CLOTH_LABEL
    np.testing.assert_allclose(depth[seen], 1.2, rtol=1e-6)
    assert np.all(np.isinf(depth[~seen]))
    P = segment_depth(depth, label, [CLOTH_LABEL], CAMERA.info(), CAMERA.X_WC())
    assert len(P) > 1000
    assert np.all(np.abs(P[:, :2]) <= 0.1 + 0.003) and np.allclose(P[:, 2], 0.0, atol=1e-6)
    area = len(P) * (1.2 / CAMERA.info().focal_x()) ** 2  # a pixel's footprint at the square's depth
    assert area == pytest.approx(0.04, rel=0.02)
    sphere = np.array([[0.0, 0.0, 0.1, 0.03]])
    depth, label = render_depth(CAMERA, X, tri, sphere)
    P = segment_depth(depth, label, [HAND_LABEL], CAMERA.info(), CAMERA.X_WC())
    assert len(P) > 100
    np.testing.assert_allclose(np.linalg.norm(P - sphere[0, :3], axis=1), 0.03, atol=1e-4)
    assert (label == CLOTH_LABEL).sum() < seen.sum()  # the sphere hides part of the square


def test_fold_step_mirrors_across_its_line_and_checks_its_fields():
    step = FoldStep("fold", [[-0.3, 0.2]], line=[[-0.2, -0.2], [-0.2, 0.2]])
    np.testing.assert_allclose(step.targets(np.array([[-0.3, 0.2]]), np.array([[-0.2, -0.2], [-0.2, 0.2]])),
                               [[-0.1, 0.2]])
    turn = FoldStep("turn", [[0.0, 0.0], [0.2, 0.0]], kind="carry", turn_deg=90.0, shift=[0.0, 0.1])
    np.testing.assert_allclose(turn.targets(np.array([[0.0, 0.0], [0.2, 0.0]]), None), [[0.1, 0.0], [0.1, 0.2]],
                               atol=1e-12)
    assert len(default_fold_steps()) == 8
    with pytest.raises(ValueError, match="kind"):
        FoldStep("x", [[0.0, 0.0]], kind="twist").validate()
    with pytest.raises(ValueError, match="line"):
        FoldStep("x", [[0.0, 0.0]]).validate()
    with pytest.raises(ValueError, match="grasp"):
        FoldStep("x").validate()
    assert FoldScript().total_time() == pytest.approx(0.5 + 8 * 3.7)


def test_grasped_nodes_and_visible_nodes_on_a_two_layer_sheet():
    mesh = tshirt_mesh()
    X = mesh.X0.copy()
    top = X[:, 0] < -0.2  # the left sleeve, laid over the body 3.5 cm up
    X[top, 0] = -0.4 - X[top, 0]
    X[top, 2] = 0.035
    pinch = X[int(np.argmax(np.where(top, X[:, 1], -np.inf)))]
    nodes, offsets = grasped_nodes(X, pinch, 0.035, "all")
    assert (~top[nodes]).any() and top[nodes].any()  # the stack there
    nodes_top, _ = grasped_nodes(X, pinch, 0.035, "top")
    assert top[nodes_top].all() and len(nodes_top) < len(nodes)
    np.testing.assert_allclose(offsets, X[nodes] - pinch)
    seen = visible_nodes(X, mesh, CameraConfig(position=[0.05, 0.0, 1.2], width=160, height=120))
    under = (~top) & (X[:, 0] < -0.08 + 1e-9) & (X[:, 0] > -0.2 + 1e-9) & (X[:, 1] > 0.07 + 0.02)
    assert seen[top].mean() > 0.9 and seen[under].mean() < 0.2
    with pytest.raises(ValueError, match="layer"):
        grasped_nodes(X, pinch, 0.035, "bottom")


def test_cloth_observer_follows_a_sliding_shirt_from_its_first_cloud():
    """The flat shirt slid 2 cm/s (2.2 mm a frame) for 20 frames: the observer, started from the first rendered cloud,
    stays within 10 mm on average; holding the first estimate is 4 cm off by the end.  (In-plane motion of a flat
    sheet shows only at its boundary: at 1 cm a frame the registration falls behind, docs/notes/deformable.md.)"""
    mesh = tshirt_mesh()
    p = ClothObserverParams()
    ex = neighbour_pairs(mesh)
    rng = np.random.default_rng(0)
    truth = [mesh.X0 + [0.002 * k, 0.001 * k, 0.002] for k in range(21)]
    clouds = []
    for X in truth:
        depth, label = render_depth(CAMERA, X, mesh.triangles)
        clouds.append(downsample_cloud(segment_depth(depth, label, [CLOTH_LABEL], CAMERA.info(), CAMERA.X_WC()),
                                       p, rng))
    assert all(len(c) == p.points for c in clouds)
    X0, s2 = first_cloth_estimate(clouds[0], mesh, p)
    st = ObserverState(X0.copy(), np.zeros_like(X0), s2)
    err = []
    for Y, X in zip(clouds[1:], truth[1:]):
        st, info = cloth_observer_step(st, Y, mesh, p, ex)
        assert info.healthy
        err.append(np.linalg.norm(st.X - X, axis=1).mean())
    assert np.mean(err) < 0.010, np.mean(err)
    assert np.linalg.norm(X0 - truth[-1], axis=1).mean() > 0.04
    held, info = cloth_observer_step(st, clouds[0][:5], mesh, p, ex)
    assert not info.healthy and "min_points" in info.reason
    np.testing.assert_array_equal(held.X, st.X)
    with pytest.raises(ValueError, match="kp"):
        ClothObserverParams(kp=-1.0).validate()


def test_cloth_tracking_quick_run(tmp_path):
    """The scenario's first step (a sleeve folded in): the observer beats doing nothing by a clear margin."""
    from scenarios.cloth_tracking import main

    results = main(["--quick", "--no-replay", "--out", str(tmp_path)])
    s = results["summary"]
    err = s["mean_node_error_mm"]
    assert s["frames"] == 42 and s["unhealthy_frames_spr"] == 0
    assert err["spr"] < 0.8 * err["hold"], err
    assert err["spr"] <= 20.0, err
    assert (tmp_path / "tracking_error.png").exists() and (tmp_path / "configurations.png").exists()


def test_cloth_observer_leafsystem_matches_the_functions():
    """The LeafSystem on PointClouds fed each frame gives the node estimates of the function loop on the same
    down-sampled clouds; a gripper closed over frames 3-6 moves the nodes it pinched with it."""
    from pydrake.systems.analysis import Simulator

    from leafsystems.deformable.cloth_observer import update_holds
    from leafsystems.deformable.cloth_observer_system import GRIPPER_OPEN, GRIPPER_PINCH_ALL, ClothObserver
    from leafsystems.deformable.perception import to_point_cloud

    mesh = tshirt_mesh()
    p = ClothObserverParams()
    truth = [mesh.X0 + [0.002 * k, 0.0, 0.002] for k in range(9)]
    raw = []
    for X in truth:
        depth, label = render_depth(CAMERA, X, mesh.triangles)
        raw.append(segment_depth(depth, label, [CLOTH_LABEL], CAMERA.info(), CAMERA.X_WC()))
    X0 = truth[0]
    pinch = lambda k: X0[0] + [0.0, 0.0, 0.01 * k]  # noqa: E731  the hem corner lifted 1 cm a frame
    modes = [GRIPPER_PINCH_ALL if 3 <= k <= 6 else GRIPPER_OPEN for k in range(9)]
    system = ClothObserver(mesh, X0, p, grippers=1)
    sim = Simulator(system)
    ctx = sim.get_mutable_context()
    st = ObserverState(X0.copy(), np.zeros_like(X0), 1e-4)
    ex = neighbour_pairs(mesh)
    holding = [None]
    for k in range(1, 9):
        system.GetInputPort("point_cloud").FixValue(ctx, to_point_cloud(raw[k]))
        system.GetInputPort("grippers").FixValue(ctx, np.r_[pinch(k), modes[k]])
        sim.AdvanceTo((k + 0.5) * p.period)  # the update at k periods
        Y = downsample_cloud(raw[k].astype(np.float32).astype(float), p, np.random.default_rng([0, k]))
        closed = modes[k - 1] != GRIPPER_OPEN and modes[k] != GRIPPER_OPEN
        start = np.array([pinch(k - 1) if closed else np.full(3, np.nan)])
        holding, held = update_holds(holding, st.X, start, np.array([pinch(k)]), ["all"], 0.035)
        st, info = cloth_observer_step(st, Y, mesh, p, ex, held=held)
        X_sys = system.GetOutputPort("node_positions").Eval(system.GetMyContextFromRoot(ctx)).reshape(-1, 3)
        np.testing.assert_allclose(X_sys, st.X, atol=1e-9)
        if k == 6:  # the hem corner, on the table when the gripper closed (frame 3), went up with it by 3 cm
            assert abs(st.X[0, 2] - (0.002 + 0.03)) < 1e-3
    assert st.X[0, 2] < 0.03  # let go: it falls
