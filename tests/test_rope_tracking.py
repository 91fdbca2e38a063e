"""Rope perception (camera, segmentation, corruption) and a --quick smoke run of scenarios.rope_tracking."""
import json

import numpy as np
import pytest
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
from pydrake.perception import BaseField, DepthImageToPointCloud
from pydrake.systems.framework import DiagramBuilder
from replay_check import check_replay

from leafsystems.deformable.perception import (CameraConfig, CloudCorruption, PerceptionConfig, hidden_test, occlude_near, segment_depth)
from leafsystems.deformable.rope_cloud import RopeCloud
from diagrams.cameras import add_rope_camera
from models.rope import RopeSpec, add_rope, add_table, straight_rope_pose


def _scene(corruption=CloudCorruption()):
    b = DiagramBuilder()
    plant, sg = AddMultibodyPlant(MultibodyPlantConfig(time_step=1e-3), b)
    add_table(plant)
    rope = add_rope(plant, RopeSpec(n_links=20), scene_graph=sg)
    plant.Finalize()
    cam = CameraConfig(width=320, height=240)
    sensor = add_rope_camera(b, sg, cam)
    cloud = b.AddSystem(RopeCloud([int(x.index()) for x in rope.links], PerceptionConfig(camera=cam,
                                                                                         corruption=corruption)))
    b.Connect(sensor.depth_image_32F_output_port(), cloud.GetInputPort("depth_image"))
    b.Connect(sensor.label_image_output_port(), cloud.GetInputPort("label_image"))
    dipc = b.AddSystem(DepthImageToPointCloud(cam.info(), fields=BaseField.kXYZs))
    b.Connect(sensor.depth_image_32F_output_port(), dipc.depth_image_input_port())
    b.Connect(sensor.body_pose_in_world_output_port(), dipc.camera_pose_input_port())
    d = b.Build()
    ctx = d.CreateDefaultContext()
    pc = plant.GetMyContextFromRoot(ctx)
    straight_rope_pose(plant, pc, rope, [-0.2, 0.05, 0.005], heading=0.4)
    return d, ctx, plant, rope, sensor, cloud, dipc, cam


def test_segmented_points_match_depth_image_to_point_cloud_and_lie_on_the_rope():
    d, ctx, plant, rope, sensor, cloud, dipc, cam = _scene()
    sc = sensor.GetMyContextFromRoot(ctx)
    depth = sensor.depth_image_32F_output_port().Eval(sc)
    label = sensor.label_image_output_port().Eval(sc)
    labels = [int(x.index()) for x in rope.links]
    P = segment_depth(depth.data, label.data, labels, cam.info(), cam.X_WC())
    assert len(P) > 200
    # second computation: Drake's DepthImageToPointCloud (pixel order, row-major), masked by the same labels
    full = dipc.point_cloud_output_port().Eval(dipc.GetMyContextFromRoot(ctx)).xyzs().T
    mask = np.isin(np.asarray(label.data).ravel(), labels)
    np.testing.assert_allclose(P, full[mask], atol=1e-5)
    # every point is on the top of a link: within a radius of the centre line, above the table
    c = rope.link_centres(plant, plant.GetMyContextFromRoot(ctx))
    dist = np.min(np.linalg.norm(P[:, None, :] - c[None], axis=2), axis=1)
    assert dist.max() < 0.5 * rope.spec.link_length + rope.spec.radius + 1e-3
    assert P[:, 2].min() > 0.0 and P[:, 2].max() < 2 * rope.spec.radius + 1e-3


def test_rope_cloud_downsamples_and_corrupts_reproducibly():
    from scenarios.rope_tracking import frame_cloud

    corr = CloudCorruption(noise_std=0.003, outlier_ratio=0.5, occlusion_radius=0.1, occlusion_center=[0.0, 0.1],
                           seed=4)
    d, ctx, plant, rope, sensor, cloud, dipc, cam = _scene(corr)
    Y, occ = cloud.cloud_array(cloud.GetMyContextFromRoot(ctx))
    sc = sensor.GetMyContextFromRoot(ctx)
    raw = segment_depth(sensor.depth_image_32F_output_port().Eval(sc).data,
                        sensor.label_image_output_port().Eval(sc).data, [int(x.index()) for x in rope.links],
                        cam.info(), cam.X_WC())
    Y_off, occ_off = frame_cloud(raw, 0, corr, 0.008)  # the scenario's offline pipeline
    np.testing.assert_allclose(Y, Y_off)
    np.testing.assert_allclose(occ, occ_off)
    np.testing.assert_array_equal(occ, [0.0, 0.1, 0.1])  # the configured cylinder, not one fitted to the points
    clean = frame_cloud(raw, 0, CloudCorruption(), 0.008)[0]
    occluded = frame_cloud(raw, 0, CloudCorruption(occlusion_radius=0.1, occlusion_center=[0.0, 0.1]), 0.008)[0]
    assert len(occluded) < len(clean) < len(raw)
    assert np.all(np.hypot(occluded[:, 0], occluded[:, 1] - 0.1) > 0.1 - 0.008)  # nothing seen inside it
    by_fraction = frame_cloud(raw, 0, CloudCorruption(occlusion_fraction=0.3, occlusion_center=[0.0, 0.1]), 0.008)
    assert len(by_fraction[0]) < len(clean) and by_fraction[1][2] == 0.0  # hidden, but no occluder is told
    assert len(Y) == len(occluded) + round(0.5 * len(occluded))  # + 50 % outliers
    pc = cloud.GetOutputPort("point_cloud").Eval(cloud.GetMyContextFromRoot(ctx))
    np.testing.assert_allclose(pc.xyzs().T, Y, atol=1e-6)


def test_occlude_near_drops_the_nearest_fraction():
    rng = np.random.default_rng(0)
    P = rng.uniform(-1, 1, size=(1000, 3)) * [1.0, 1.0, 0.1]
    kept, r = occlude_near(P, [0.2, -0.1], 0.3)
    assert len(kept) == 700
    d_kept = np.linalg.norm(kept[:, :2] - [0.2, -0.1], axis=1)
    d_all = np.sort(np.linalg.norm(P[:, :2] - [0.2, -0.1], axis=1))
    assert d_kept.min() >= d_all[299] and r == d_all[299]
    # the blind set: the occluder cylinder and everything outside the image
    hidden = hidden_test(CameraConfig(), [0.2, -0.1, r])
    outside, near_edge = _outside(kept)
    assert outside.any() and (~outside).any()
    np.testing.assert_array_equal(hidden(kept)[~near_edge], outside[~near_edge])
    assert hidden(np.array([[0.2, -0.1, 0.0], [5.0, 0.0, 0.0]])).all()
    with pytest.raises(ValueError, match="occlusion_fraction"):
        CloudCorruption(occlusion_fraction=1.0).validate()
    with pytest.raises(ValueError, match="occlusion_radius"):
        CloudCorruption(occlusion_radius=-0.1).validate()
    with pytest.raises(ValueError, match="both"):
        CloudCorruption(occlusion_radius=0.1, occlusion_fraction=0.2).validate()


def _outside(P):
    """Points outside the default camera's image by its field of view (a second computation of hidden_test), and
    those within 1 % of the edge (where the pixel-centre convention decides)."""
    cam = CameraConfig()
    h = cam.position[2] - P[:, 2]
    half_y = h * np.tan(np.radians(cam.fov_y_deg) / 2)
    half_x = half_y * cam.width / cam.height
    ax, ay = np.abs(P[:, 0] - cam.position[0]) / half_x, np.abs(P[:, 1] - cam.position[1]) / half_y
    return (ax > 1) | (ay > 1), (np.abs(ax - 1) < 0.01) | (np.abs(ay - 1) < 0.01)


def test_quick_scenario_runs(tmp_path):
    from scenarios.rope_tracking import main

    cfg = tmp_path / "cfg.yaml"
    cfg.write_text("n_links: 20\nquick_duration: 1.0\ntiming_repeats: 2\ntiming_sizes: [100, 200]\n"
                   "waypoint_t: [0.0, 1.0]\nwaypoint_x: [-0.2, -0.15]\nwaypoint_y: [0.0, 0.08]\n"
                   "waypoint_z: [0.006, 0.006]\n")
    main(["--quick", "--out", str(tmp_path), "--config", str(cfg)])
    r = json.loads((tmp_path / "results.json").read_text())
    s = r["summary"]
    assert set(s["mean_tracking_error_mm"]) == {"clean", "noise", "outliers", "occlusion"}
    assert set(s["registration_ms"]) == {"100", "200"}
    assert s["observer_step_ms"] > 0
    assert all(np.isfinite(v) for v in s["mean_tracking_error_mm"].values())
    assert r["simulation"]["frames"] == 10
    assert (tmp_path / "tracking_error.png").exists()
    check_replay(tmp_path / "replay.html", ["rope"])


def _crossings_brute_force(X):
    """Second computation of self_crossings: solve a + s u = b + t v for every segment pair, 0 < s, t < 1."""
    out = []
    for i in range(len(X) - 1):
        for j in range(i + 2, len(X) - 1):
            u, v = X[i + 1, :2] - X[i, :2], X[j + 1, :2] - X[j, :2]
            M = np.column_stack([u, -v])
            if abs(np.linalg.det(M)) < 1e-14:
                continue
            s, t = np.linalg.solve(M, X[j, :2] - X[i, :2])
            if 0 < s < 1 and 0 < t < 1:
                out.append((i, j))
    return out


def test_self_crossings_match_a_brute_force_segment_intersection():
    from models.rope_shapes import self_crossings

    rng = np.random.default_rng(5)
    straight = np.column_stack([np.linspace(0, 1, 50), np.zeros(50), np.zeros(50)])
    assert self_crossings(straight).shape == (0, 2)
    found = 0
    for _ in range(20):  # random walks in the plane: some cross themselves, some do not
        X = np.column_stack([np.cumsum(rng.normal(size=(10, 2)) * 0.02, axis=0), rng.uniform(0, 0.01, 10)])
        got = [tuple(p) for p in self_crossings(X)]
        assert got == _crossings_brute_force(X)
        found += bool(got)
    assert 0 < found < 20
