"""Grasping by analogy (Ch. 5): the grasp map and isotropy index against a hand-computed case, the line search,
the orientation search, segmentation, grasp transfer of a rigidly moved object, exact classification of the sources,
the objects, the database file, and a quick scenario run that lifts."""
import json
import math

import numpy as np
import pytest
from replay_check import check_replay

from leafsystems.grasping.alignment import dissimilarity, mean_min_distance
from leafsystems.grasping.classification import ClassifierConfig, classify, register_source
from leafsystems.grasping.database import GraspDatabase
from leafsystems.grasping.rating import RatingConfig, grasp_map, isotropy_index, rate_grasps
from leafsystems.grasping.refinement import (GripperGeometry, RefinementConfig, collides, orientation_samples,
                                             quaternion_deviation, refine)
from leafsystems.grasping.segmentation import SegmentationConfig, fuse_clouds, mask_background, segment_objects
from leafsystems.registration.transfer import transfer_poses
from models.make_grasp_database import DEFAULT_PATH
from models.objects import FAMILIES, grasp_frame, object_grasps, sample_object, source_object


@pytest.fixture(scope="module")
def db():
    return GraspDatabase.load(DEFAULT_PATH)


def _rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


# ---------------------------------------------------------------------------------------------- rating (5.9)

def test_grasp_map_and_isotropy_index_match_the_hand_computed_case():
    """Two soft-finger contacts at ±(w/2) x about the object origin, normals ∓x: G G^T = diag(2 I, 2, w²/2, w²/2),
    so σ = (√2 ×4, w/√2 ×2) and Q = w/2 (docs/derivations/grasping.md, section 3)."""
    w = 0.04
    C = np.array([[w / 2, 0, 0], [-w / 2, 0, 0]])
    N = np.array([[-1.0, 0, 0], [1.0, 0, 0]])
    G = grasp_map(C, N, np.zeros(3))
    assert G.shape == (6, 8)
    # the hand-written map: contact frames R_i = [t1, t2, n_i], G_i = [[R_i, 0], [p_i^ R_i, n_i]]
    for i in range(2):
        R = G[:3, 4 * i:4 * i + 3]
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        np.testing.assert_allclose(R[:, 2], N[i])
        p = C[i]
        hat = np.array([[0, -p[2], p[1]], [p[2], 0, -p[0]], [-p[1], p[0], 0]])
        np.testing.assert_allclose(G[3:, 4 * i:4 * i + 3], hat @ R, atol=1e-12)
        np.testing.assert_allclose(G[3:, 4 * i + 3], N[i])
        np.testing.assert_allclose(G[:3, 4 * i + 3], 0.0)
    np.testing.assert_allclose(G @ G.T, np.diag([2, 2, 2, 2, w**2 / 2, w**2 / 2]), atol=1e-12)
    sv = np.linalg.svd(G, compute_uv=False)
    np.testing.assert_allclose(sv, [math.sqrt(2)] * 4 + [w / math.sqrt(2)] * 2, rtol=1e-12)
    assert isotropy_index(G) == pytest.approx(w / 2, rel=1e-12)


def test_isotropy_index_is_invariant_to_rotating_the_grasp():
    rng = np.random.default_rng(0)
    C = rng.normal(scale=0.03, size=(2, 3))
    a = (C[0] - C[1]) / np.linalg.norm(C[0] - C[1])
    q = isotropy_index(grasp_map(C, np.array([-a, a]), np.zeros(3)))
    from scipy.spatial.transform import Rotation

    R = Rotation.random(random_state=1).as_matrix()
    q2 = isotropy_index(grasp_map(C @ R.T, np.array([-a, a]) @ R.T, np.zeros(3)))
    assert q2 == pytest.approx(q, rel=1e-9)


def _box_cloud(size, spacing=0.004, center=(0.0, 0.0, 0.0)):
    """Points on the top and side faces of an axis-aligned box resting on z = 0 (the cameras' view)."""
    lx, ly, lz = size
    xs, ys = (np.arange(-l / 2, l / 2 + 1e-9, spacing) for l in (lx, ly))
    zs = np.arange(0.0, lz + 1e-9, spacing)
    top = np.array([[x, y, lz] for x in xs for y in ys])
    sides = np.array([[x, s * ly / 2, z] for x in xs for z in zs for s in (-1, 1)]
                     + [[s * lx / 2, y, z] for y in ys for z in zs for s in (-1, 1)])
    return np.vstack([top, sides]) + np.array([center[0], center[1], 0.0])


def test_line_search_finds_the_contacts_and_rejects_bad_poses():
    P = _box_cloud((0.03, 0.12, 0.02))
    down = (0.0, 0.0, -1.0)
    poses = np.stack([grasp_frame((0, 0, 0.01), (1, 0, 0), down),  # across the 3 cm width
                      grasp_frame((0.2, 0, 0.01), (1, 0, 0), down),  # off the object
                      grasp_frame((0, 0, 0.01), (0, 1, 0), down)])  # along the 12 cm length: wider than the jaws
    r = rate_grasps(P, poses, RatingConfig(), table_z=0.0)
    assert r[0].Q > 0 and r[0].width == pytest.approx(0.03, abs=1e-9)
    np.testing.assert_allclose(np.sort(r[0].contacts[:, 0]), [-0.015, 0.015], atol=1e-9)
    assert r[1].Q == -1.0 and "not on the object" in r[1].reason
    assert r[2].Q == -1.0 and "wider than the jaws" in r[2].reason
    flat = _box_cloud((0.03, 0.12, 0.004))  # 4 mm tall: too low for the pads above the table
    assert rate_grasps(flat, poses[:1], RatingConfig(), table_z=0.0)[0].reason == "too low to pinch above the table"


# ---------------------------------------------------------------------------------------------- refinement (5.10)

def test_quaternion_deviation_is_in_0_1_and_sign_free():
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(2)
    for _ in range(20):
        R0, R1 = Rotation.random(2, random_state=rng.integers(1 << 30)).as_matrix()
        d = quaternion_deviation(R0, R1)
        assert 0.0 <= d <= 1.0
        assert quaternion_deviation(R0, R0) == pytest.approx(0.0, abs=1e-12)
        angle = np.linalg.norm(Rotation.from_matrix(R0.T @ R1).as_rotvec())
        assert d == pytest.approx(1 - math.cos(angle / 2), abs=1e-9)


def test_orientation_samples_turn_about_the_grasp_axis_only():
    R0 = grasp_frame((0, 0, 0), (0, 1, 0), (0, 0, -1))[:3, :3]
    S = orientation_samples(R0, 12)
    assert len(S) == 24 and S[0][0] == pytest.approx(0.0, abs=1e-12)
    assert [d for d, _ in S] == sorted(d for d, _ in S)
    for _, R in S:
        assert abs(abs(R[:, 0] @ R0[:, 0]) - 1.0) < 1e-12  # the axis line is kept (either finger assignment)


def test_collision_test_sees_the_cloud_in_the_fingers_and_the_table():
    geom, cfg = GripperGeometry(), RefinementConfig()
    X = grasp_frame((0.0, 0.0, 0.05), (1, 0, 0), (0, 0, -1))
    opening = 0.04
    assert not collides(X, np.array([[0.0, 0.0, 0.05]]), geom, opening, 0.0, cfg)  # between the jaws
    assert collides(X, np.array([[0.025, 0.0, 0.06]]), geom, opening, 0.0, cfg)  # in a finger
    assert not collides(X, np.array([[0.025, 0.0, 0.035]]), geom, opening, 0.0, cfg)  # below the fingertips
    low = X.copy()
    low[2, 3] = 0.004  # the fingertips 4 mm below the centre: under the table
    assert collides(low, np.zeros((1, 3)) + [1, 1, 1], geom, opening, 0.0, cfg)


def test_refine_falls_to_a_feasible_orientation_and_reports_none_without_one():
    P = _box_cloud((0.03, 0.12, 0.02), center=(0.6, 0.0, 0.0))
    X0 = grasp_frame((0.6, 0.0, 0.012), (1, 0, 0), (0, 0, -1))
    seen = []

    def reachable(way):  # only approaches tilted at least 20° from the vertical count as reachable
        seen.append(way)
        return way[2][2, 2] > -math.cos(math.radians(20))

    r = refine(X0, P, 0.03, reachable, 0.0)
    assert r is not None and r.tested > 1 and r.cost > 0
    assert abs(r.X_WG[:3, 0] @ X0[:3, 0]) == pytest.approx(1.0)
    assert len(r.waypoints) == 4 and r.waypoints[3][2, 3] == pytest.approx(r.X_WG[2, 3] + 0.11)
    assert refine(X0, P, 0.03, lambda way: False, 0.0) is None


# ---------------------------------------------------------------------------------------------- segmentation

def test_background_mask_keeps_what_stands_in_front_of_the_empty_workspace():
    bg = np.full((4, 5), 1.0, np.float32)
    bg[0, 0] = np.inf  # saw nothing
    d = bg.copy()
    d[1, 1] = 0.99  # 1 cm in front: foreground
    d[2, 2] = 0.999  # 1 mm: noise on the table
    d[0, 0] = 1.5  # in front of "nothing"
    m = mask_background(d, bg, 0.003)
    assert np.isfinite(m).sum() == 2 and m[1, 1] == pytest.approx(0.99) and m[0, 0] == pytest.approx(1.5)


def test_cell_cloud_is_the_masked_back_projection_of_both_cameras():
    """The cell's BackgroundMask → DepthImageToPointCloud → CloudFusion chain against a second computation: the
    pinhole back-projection of the masked depth images in numpy, camera by camera, in pixel order."""
    from diagrams.grasping_cell import GraspingCell
    from models.objects import rest_pose

    cell = GraspingCell(spec=source_object("pliers"), robot=False)
    cell.place_object(rest_pose([0.6, 0.02], 0.7, 0.0, 0.0))
    cell.capture_background()
    P = cell.cloud()
    seg = cell.cfg.segmentation
    parts = []
    for cam, mask in zip(cell.cfg.cameras, cell.masks):
        d = mask.GetOutputPort("depth_image").Eval(mask.GetMyContextFromRoot(cell.root)).data[:, :, 0]
        info, X = cam.info(), cam.X_WC()
        v, u = np.nonzero(np.isfinite(d))
        z = d[v, u].astype(float)
        p_C = np.stack([(u - info.center_x()) * z / info.focal_x(), (v - info.center_y()) * z / info.focal_y(), z], 1)
        parts.append(p_C @ X.rotation().matrix().T + X.translation())
    Q = fuse_clouds(parts, seg.workspace_lo, seg.workspace_hi)
    np.testing.assert_allclose(P, Q, atol=2e-5)
    assert 1000 < len(P) < 10_000 and P[:, 2].min() > 0.001  # the pliers only, not the table
    cluster = segment_objects(P, seg)[0]
    assert 300 < len(cluster) < 600  # 5 mm voxels of an 18 cm pair of pliers (Table 5.2: 1419 for the dissertation's)


def test_segment_objects_separates_two_objects_and_reports_an_empty_scene():
    A = _box_cloud((0.05, 0.05, 0.04), 0.002, (0.5, 0.0))
    B = _box_cloud((0.03, 0.08, 0.02), 0.002, (0.7, 0.1))
    cfg = SegmentationConfig()
    P = fuse_clouds([A, np.vstack([B, [[np.nan, 0, 0]], [[9.0, 9.0, 9.0]]])], cfg.workspace_lo, cfg.workspace_hi)
    clusters = segment_objects(P, cfg)
    assert len(clusters) == 2
    assert np.linalg.norm(clusters[0].mean(0)[:2] - [0.5, 0.0]) < 0.01  # the larger first
    assert segment_objects(np.zeros((0, 3)), cfg) == []
    assert len(clusters[0]) < len(A) / 3  # one point per 5 mm voxel of the 2 mm sampling


# ------------------------------------------------------------------------------------- transfer, classification

def test_transfer_of_a_rigidly_moved_object_reproduces_the_rigidly_moved_grasps(db):
    """(5.3)-(5.5) through SPR: the source cloud turned by a heading and moved on the table; every transferred
    grasp lands within 2 mm and 3° (axis) of the demonstrated grasp moved the same way."""
    for family, yaw in (("pliers", 1.1), ("manipulator", -2.4)):
        e = db[family]
        R, t = _rz(yaw), np.array([0.6, -0.05, 0.0])
        Y = e.cloud_full @ R.T + t
        m = register_source(e, Y, ClassifierConfig(), 0.0, family)
        G = transfer_poses(m.mapping, e.grasps)
        X = np.eye(4)
        X[:3, :3], X[:3, 3] = R, t
        G_true = np.einsum("ij,kjl->kil", X, e.grasps)
        np.testing.assert_allclose(G[:, :3, 3], G_true[:, :3, 3], atol=2e-3)
        cos = np.abs(np.sum(G[:, :3, 0] * G_true[:, :3, 0], axis=1))
        assert np.all(cos > math.cos(math.radians(3)))
        np.testing.assert_allclose(np.einsum("kab,kac->kbc", G[:, :3, :3], G[:, :3, :3]),
                                   np.repeat(np.eye(3)[None], len(G), 0), atol=1e-9)
        assert np.all(np.linalg.det(G[:, :3, :3]) > 0)


@pytest.mark.parametrize("method", ["icp", "cpd"])
def test_the_baselines_transfer_a_rigidly_moved_source_too(db, method):
    """Rigid ICP (open3d) and CPD (pycpd) maps through the same transfer: a rigid motion is within their reach."""
    e = db["wrench"]
    R, t = _rz(-0.8), np.array([0.55, 0.08, 0.0])
    Y = e.cloud_full @ R.T + t
    m = register_source(e, Y, ClassifierConfig(method=method), 0.0, "wrench")
    G = transfer_poses(m.mapping, e.grasps)
    X = np.eye(4)
    X[:3, :3], X[:3, 3] = R, t
    np.testing.assert_allclose(G[:, :3, 3], np.einsum("ij,kjl->kil", X, e.grasps)[:, :3, 3], atol=3e-3)
    if method == "icp":
        np.testing.assert_allclose(m.mapping.jacobian(e.grasps[:, :3, 3]), np.repeat(m.mapping.R[None], len(G), 0))
        assert m.distortion == pytest.approx(0.0, abs=1e-9)
    else:  # the CPD map's Jacobian against central differences
        z = e.grasps[:1, :3, 3]
        J = m.mapping.jacobian(z)[0]
        h = 1e-6
        Jn = np.stack([(m.mapping.transform(z + h * np.eye(3)[i]) - m.mapping.transform(z - h * np.eye(3)[i]))[0]
                       / (2 * h) for i in range(3)], axis=1)
        np.testing.assert_allclose(J, Jn, atol=1e-6)


def test_classification_of_the_sources_themselves_is_exact(db):
    rng = np.random.default_rng(3)
    for k, f in enumerate(db.families):
        R, t = _rz(rng.uniform(-math.pi, math.pi)), np.r_[0.6 + rng.uniform(-0.05, 0.05), rng.uniform(-0.05, 0.05), 0]
        Y = db[f].cloud @ R.T + t + rng.normal(scale=5e-4, size=db[f].cloud.shape)  # the scenario's sensor noise
        c = classify(Y, db)
        assert c.family == f and c.index == k
        assert c.scores[k] < 0.5 * np.delete(c.scores, k).min()


def test_a_registration_that_goes_non_finite_is_no_match_not_a_crash(db):
    """A noise-free copy of the manipulator's cloud drives SPR's σ² to its floor, where the dense float32 E-step
    overflows; the classifier scores that source inf instead of raising."""
    c = classify(db["manipulator"].cloud @ _rz(0.4).T + [0.6, 0.0, 0.0], db)
    assert c.scores.shape == (6,) and not np.any(np.isnan(c.scores))
    assert c.family in (None, "manipulator")


def test_dissimilarity_is_symmetric_and_zero_on_identical_sets():
    rng = np.random.default_rng(4)
    A, B = rng.normal(size=(50, 3)), rng.normal(size=(70, 3))
    assert dissimilarity(A, B) == pytest.approx(dissimilarity(B, A))
    assert dissimilarity(A, A) == 0.0
    assert mean_min_distance(A, A[:1]) == pytest.approx(np.linalg.norm(A - A[0], axis=1).mean())


# ---------------------------------------------------------------------------------------------- objects, database

@pytest.mark.parametrize("family", FAMILIES)
def test_objects_rest_on_the_table_with_a_realistic_mass_and_their_grasps(family):
    rng = np.random.default_rng(5)
    for spec in [source_object(family)] + [sample_object(family, rng) for _ in range(3)]:
        assert spec.corners()[:, 2].min() == pytest.approx(0.0, abs=1e-9)
        assert 0.015 < spec.mass() < 1.0  # kg
        names, G = object_grasps(spec)
        assert 3 <= len(names) <= 6 and G.shape == (len(names), 4, 4)
        np.testing.assert_allclose(np.einsum("kab,kac->kbc", G[:, :3, :3], G[:, :3, :3]),
                                   np.repeat(np.eye(3)[None], len(G), 0), atol=1e-9)


def test_the_database_file_round_trips(db, tmp_path):
    assert db.families == list(FAMILIES)
    for f in db.families:
        assert 3 <= len(db[f].names) <= 6 and np.isfinite(db[f].threshold)
    path = tmp_path / "db.npz"
    db.save(path)
    again = GraspDatabase.load(path)
    for f in db.families:
        np.testing.assert_array_equal(again[f].cloud, db[f].cloud)
        np.testing.assert_array_equal(again[f].grasps, db[f].grasps)
        assert again[f].names == db[f].names and again[f].threshold == db[f].threshold
    with pytest.raises(ValueError, match="make_grasp_database"):
        GraspDatabase.load(tmp_path / "missing.npz")
    np.load(path, allow_pickle=False).close()  # no pickles


# ---------------------------------------------------------------------------------------------- the scenario

def test_quick_scenario_lifts_and_reports_the_bad_inputs(tmp_path):
    from scenarios.grasping import main

    main(["--quick", "--out", str(tmp_path)])
    r = json.loads((tmp_path / "results.json").read_text())
    s = r["summary"]
    assert s["classification_accuracy"] == 1.0
    assert s["success_rate"] == 1.0 and s["families"]["wrench"]["outcomes"] == {"lifted": 1}
    ex = r["trials"][0]["methods"]["spr"]["execution"]
    assert ex["rise"] >= 0.10 and ex["slip_mm"] < 5.0 and ex["slip_deg"] < 5.0
    assert len(s["confusion"]) == 6 and all(len(row) == 6 for row in s["confusion"])
    assert s["spr_ms"] > 0 and 100 < s["points"] < 2500
    assert s["bad_inputs"]["empty_workspace"] == "no_object"
    assert s["bad_inputs"]["stray_points"] == "no_object"
    assert s["bad_inputs"]["out_of_reach"] == "no_feasible_grasp"
    assert s["bad_inputs"]["unknown_family"] == "unknown_family"
    assert (tmp_path / "confusion.png").exists() and (tmp_path / "transferred_grasps.png").exists()
    check_replay(tmp_path / "replay.html", ["object", "gripper"])


def test_a_detected_drop_is_retried_with_the_next_grasp():
    """Cable adapter 5 of seed 0: its strain-relief grasp closes on nothing; the wrist sensor sees no load after the
    lift, so the arm goes home, looks again and lifts it by a plug.  With one attempt the same object is dropped."""
    from dataclasses import replace

    from scenarios.grasping import GraspingConfig, run_trial

    cfg = GraspingConfig()
    once = run_trial(("adapter", 5, 0, replace(cfg, grasp_attempts=1), ["spr"]))["methods"]["spr"]
    assert once["outcome"] == "dropped_or_slipped" and once["drops_detected"] == 0
    assert abs(once["execution"]["held_N"]) < cfg.min_held_N
    twice = run_trial(("adapter", 5, 0, cfg, ["spr"]))["methods"]["spr"]
    assert twice["drops_detected"] == 1 and len(twice["attempts"]) == 2
    assert twice["attempts"][0] == once["attempts"][0] and twice["attempts"][1] != twice["attempts"][0]
    assert twice["outcome"] == "lifted" and twice["success"]
    assert twice["execution"]["held_N"] > 0.8 * 9.81 * 0.037  # the adapter's weight (37 g) is on the wrist
