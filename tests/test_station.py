"""Station: F/T sign and accuracy in static contact, twist tracking, smoke runs, the bore's junction normals."""
import numpy as np
import pytest
from pydrake.geometry import Sphere
from pydrake.math import RigidTransform
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.systems.analysis import Simulator
from pydrake.multibody.tree import SpatialInertia
from pydrake.systems.framework import DiagramBuilder

import models
from diagrams.station import ObjectConfig, StationConfig, make_station
from models.testbed import contact_properties


def _sim(config, fixed=None):
    station = make_station(config)
    sim = Simulator(station)
    ctx = sim.get_mutable_context()
    for name, value in (fixed or {}).items():
        station.GetInputPort(name).FixValue(ctx, value)
    return station, sim, ctx


def _tcp_pose(station, ctx):
    return station.GetOutputPort("fanuc.X_WTcp").Eval(ctx)


def test_ft_reading_equals_contact_force_in_static_press():
    """Press the peg on a welded plate with 10 N by force mode: the reading is the contact force (within 2 %)."""
    base = StationConfig(time_step=1e-3)
    station0 = make_station(StationConfig(time_step=1e-3, hole=_no_hole()))
    X = _tcp_pose(station0, station0.CreateDefaultContext())
    plate_top = X.translation()[2] - 0.0005  # 0.5 mm below the peg's end face
    plate = ObjectConfig(name="plate", shape="box", size=[0.1, 0.1, 0.02],
                         xyz=[X.translation()[0], X.translation()[1], plate_top - 0.01], welded=True, mu=0.3)
    config = StationConfig(time_step=1e-3, hole=_no_hole(), objects=[plate], ft=base.ft)
    station, sim, ctx = _sim(config, {
        "fanuc.twist_command": np.zeros(6),
        "fanuc.wrench_command": np.array([0, 0, 0, 0, 0, 10.0]),  # push 10 N along tool z (down)
        "fanuc.compliance": np.array([0, 0, 0, 0, 0, 2e-4]),
    })
    sim.AdvanceTo(1.5)
    w_tcp = station.GetOutputPort("ft.wrench_tcp").Eval(ctx)
    X_WT = _tcp_pose(station, ctx)
    f_W = X_WT.rotation() @ w_tcp[3:]
    # Sign convention: the wrench of the environment on the tool; the plate pushes the peg up (−z of the tool).
    assert w_tcp[5] == pytest.approx(-10.0, rel=0.02)
    contacts = station.GetOutputPort("plant.contact_results").Eval(ctx)
    plant = station.GetSubsystemByName("plant")
    tool = plant.GetBodyByName("tool")
    f_contact = np.zeros(3)
    tau_contact = np.zeros(3)  # about the TCP
    for i in range(contacts.num_point_pair_contacts()):
        info = contacts.point_pair_contact_info(i)
        # contact_force() is the force on body B; the peg gets the opposite if it is body A.
        f_i = info.contact_force() * (1 if info.bodyB_index() == tool.index() else -1)
        f_contact += f_i
        tau_contact += np.cross(info.contact_point() - X_WT.translation(), f_i)
    assert contacts.num_point_pair_contacts() > 0
    np.testing.assert_allclose(f_W, f_contact, atol=0.02 * np.linalg.norm(f_contact))
    assert f_W[2] == pytest.approx(10.0, rel=0.02)
    # The torque at the TCP (Eq. 3.1 shift from the sensor) is the contact forces' moment about the TCP.
    np.testing.assert_allclose(X_WT.rotation() @ w_tcp[:3], tau_contact, atol=0.02 * np.linalg.norm(f_contact) * 0.01)
    # The sensor-to-TCP transform: the TCP is holder + peg length along the sensor's z.
    X_MTcp = station.GetOutputPort("ft.X_MTcp").Eval(ctx)
    np.testing.assert_allclose(X_MTcp.translation(), [0, 0, 0.080], atol=1e-12)


def test_ft_reads_zero_in_free_space_after_gravity_compensation_and_weight_without():
    config = StationConfig(time_step=1e-3, hole=_no_hole())
    station, sim, ctx = _sim(config, {"fanuc.twist_command": np.zeros(6)})
    sim.AdvanceTo(0.3)
    np.testing.assert_allclose(station.GetOutputPort("ft.wrench_sensor").Eval(ctx), 0, atol=1e-6)
    config.ft.gravity_compensation = False
    station, sim, ctx = _sim(config, {"fanuc.twist_command": np.zeros(6)})
    sim.AdvanceTo(0.3)
    plant = station.GetSubsystemByName("plant")
    tool = plant.GetBodyByName("tool")
    f_M = station.GetOutputPort("ft.wrench_sensor").Eval(ctx)[3:]
    R_WM = plant.EvalBodyPoseInWorld(plant.GetMyContextFromRoot(ctx), tool).rotation()
    # Uncompensated, the reading is the tool's weight: m g along world −z.
    np.testing.assert_allclose(R_WM @ f_M, [0, 0, -9.81 * tool.default_mass()], atol=1e-6)


def test_mini45_bias_is_removed_by_the_tare_to_its_noise_level():
    """A biased, noisy Mini45 at rest in free space: untared its mean reading is the bias; tared it is zero to the
    noise of the 50-sample tare (std/√50) and of the mean over the window."""
    from leafsystems.sensing.ft_sensor import FtSensorConfig, mini45

    means = {}
    for name, ft in (("tared", mini45(filter_time_constant=0.0, seed=7)),
                     ("untared", mini45(filter_time_constant=0.0, seed=7, tare_samples=0))):
        config = StationConfig(time_step=1e-3, hole=_no_hole(), ft=ft)
        station, sim, ctx = _sim(config, {"fanuc.twist_command": np.zeros(6)})
        readings = []
        for k in range(1, 201):
            sim.AdvanceTo(0.005 * k)
            readings.append(station.GetOutputPort("ft.wrench_sensor").Eval(ctx).copy())
        means[name] = np.mean(readings, axis=0)
    sensor = station.GetSubsystemByName("ft")
    bias = sensor._bias  # the per-axis draw of bias_range with the sensor's seed
    assert np.all(np.abs(bias[3:]) <= 2.0) and np.abs(bias[3:]).max() > 0.5  # a real bias, within ±2 N
    std = np.r_[[1 / 752] * 3, [1 / 16] * 3]
    assert np.all(np.abs(means["untared"] - bias) <= 4 * std / np.sqrt(200)), means["untared"] - bias
    assert np.all(np.abs(means["tared"]) <= 4 * std * np.sqrt(1 / 50 + 1 / 200)), means["tared"]
    assert FtSensorConfig().tare_samples == 0  # the plain sensor (free-space scenarios) is unchanged


def test_twist_command_gives_that_tcp_velocity():
    config = StationConfig(time_step=1e-3, hole=_no_hole())
    V_T = np.array([0.05, -0.1, 0.08, 0.03, -0.02, 0.04])  # [ω; v] in the TCP frame
    station, sim, ctx = _sim(config, {"fanuc.twist_command": V_T})
    plant = station.GetSubsystemByName("plant")
    tcp = plant.GetFrameByName("tcp")
    sim.AdvanceTo(0.3)
    pc = plant.GetMyContextFromRoot(ctx)
    V_W = tcp.CalcSpatialVelocityInWorld(pc)
    R_TW = tcp.CalcPoseInWorld(pc).rotation().inverse()
    measured = np.concatenate([R_TW @ V_W.rotational(), R_TW @ V_W.translational()])
    np.testing.assert_allclose(measured, V_T, atol=0.02 * np.linalg.norm(V_T))


def test_twist_is_limited_and_nan_is_held():
    config = StationConfig(time_step=1e-3, hole=_no_hole())
    station, sim, ctx = _sim(config, {"fanuc.twist_command": np.array([0, 0, 0, 5.0, 0, 0])})
    plant = station.GetSubsystemByName("plant")
    tcp = plant.GetFrameByName("tcp")
    sim.AdvanceTo(0.2)
    v = tcp.CalcSpatialVelocityInWorld(plant.GetMyContextFromRoot(ctx)).translational()
    assert np.linalg.norm(v) == pytest.approx(config.cartesian.max_linear_speed, rel=0.02)
    station.GetInputPort("fanuc.twist_command").FixValue(ctx, np.full(6, np.nan))
    q_before = station.GetOutputPort("fanuc.position_commanded").Eval(ctx).copy()
    sim.AdvanceTo(0.3)
    assert station.GetOutputPort("fanuc.healthy").Eval(ctx)[0] == 0.0
    np.testing.assert_allclose(station.GetOutputPort("fanuc.position_commanded").Eval(ctx), q_before, atol=1e-3)
    assert np.all(np.isfinite(station.GetOutputPort("fanuc.position_measured").Eval(ctx)))


@pytest.mark.parametrize("arms,tool", [(1, "peg"), (2, "gripper"), (1, "none")])
def test_station_smoke(arms, tool):
    config = StationConfig(arms=arms, tool=tool, hole=models_hole(arms == 1))
    station, sim, ctx = _sim(config)
    prefixes = ["fanuc"] if arms == 1 else ["fanuc_left", "fanuc_right"]
    for arm in prefixes:
        station.GetInputPort(f"{arm}.twist_command").FixValue(ctx, np.zeros(6))
    sim.AdvanceTo(1.0)
    for arm in prefixes:
        q = station.GetOutputPort(f"{arm}.position_measured").Eval(ctx)
        np.testing.assert_allclose(q, np.radians(config.q_home_deg), atol=1e-4)  # the servo holds home
    ft = "ft" if arms == 1 else "ft_left"
    assert np.all(np.isfinite(station.GetOutputPort(f"{ft}.wrench_tcp").Eval(ctx)))


def test_bad_station_config_is_refused():
    with pytest.raises(ValueError, match="config.tool"):
        make_station(StationConfig(tool="hammer"))
    with pytest.raises(ValueError, match="config.arms"):
        make_station(StationConfig(arms=3))
    with pytest.raises(ValueError, match="segments"):
        make_station(StationConfig(hole=_hole(segments=48)))


def test_bore_junction_has_no_ledge():
    """Probe both sides of the chamfer-bore junction all around the bore with small spheres pressed 20 µm into the
    wall: just below it the normal is the bore's (horizontal), just above it the chamfer's (45°) — never the vertical
    normal of a box top face hidden under the chamfer (the ledge that jammed tilted pegs at 1 mm depth)."""
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    spec = models.HoleSpec()
    models.add_hole_block(plant, plant.AddModelInstance("hole"), RigidTransform(), spec=spec)
    R = (models.PegSpec().diameter + spec.clearance) / 2
    rho, pen = 2e-4, 2e-5
    probes = []
    # One probe per angle (spaced so that probes never touch each other), alternating sides of the junction.
    for k, theta in enumerate(np.linspace(0, 2 * np.pi, 61)[:-1] + 0.013):
        below = k % 2 == 0
        body = plant.AddRigidBody(f"probe_{k}", plant.AddModelInstance(f"probe_{k}"),
                                  SpatialInertia.SolidSphereWithMass(1e-3, rho))
        plant.RegisterCollisionGeometry(body, RigidTransform(), Sphere(rho), "probe", contact_properties(0.3))
        z_junction = spec.base_height - spec.chamfer
        if below:  # centre level with the bore wall, 0.5 mm under the junction
            p = [R - rho + pen, z_junction - 5e-4]
        else:  # on the chamfer's inward normal, 0.3 mm above the junction
            r_c, z_c = R + 3e-4, z_junction + 3e-4
            p = [r_c - (rho - pen) / np.sqrt(2), z_c + (rho - pen) / np.sqrt(2)]
        probes.append((body, RigidTransform([p[0] * np.cos(theta), p[0] * np.sin(theta), p[1]]), theta, below))
    plant.Finalize()
    diagram = builder.Build()
    ctx = diagram.CreateDefaultContext()
    pc = plant.GetMyContextFromRoot(ctx)
    for body, X, *_ in probes:
        plant.SetFreeBodyPose(pc, body, X)
    query = scene_graph.get_query_output_port().Eval(scene_graph.GetMyContextFromRoot(ctx))
    inspector = query.inspector()
    by_body = {}
    for pair in query.ComputePointPairPenetration():
        # nhat_BA_W points from B into A: orient it as the normal pushing the probe out of the wall.
        probe_is_A = inspector.GetName(pair.id_A).endswith("::probe")
        probe_id = pair.id_A if probe_is_A else pair.id_B
        n = pair.nhat_BA_W if probe_is_A else -pair.nhat_BA_W
        by_body.setdefault(inspector.GetFrameId(probe_id), []).append((n, pair.depth))
    assert len(by_body) == len(probes)  # every probe touches the wall
    for body, X, theta, below in probes:
        contacts = by_body[plant.GetBodyFrameIdOrThrow(body.index())]
        inward = np.array([-np.cos(theta), -np.sin(theta)])
        n_deep, d_deep = max(contacts, key=lambda c: c[1])
        assert d_deep == pytest.approx(pen, abs=8e-6)  # (the polygon's facets sit at R)
        if below:
            assert abs(n_deep[2]) < 1e-6 and inward @ n_deep[:2] > 0.99
        else:
            assert n_deep[2] == pytest.approx(np.sqrt(0.5), abs=1e-6)
            assert inward @ n_deep[:2] == pytest.approx(np.sqrt(0.5), abs=0.01)
        for n, _ in contacts:  # shallower touches of a neighbouring piece stay between bore and chamfer normals
            assert -1e-6 < n[2] < np.sqrt(0.5) + 1e-6 and inward @ n[:2] > 0.69


def _no_hole():
    from diagrams.station import HoleConfig

    return HoleConfig(enabled=False)


def _hole(**kw):
    from diagrams.station import HoleConfig

    return HoleConfig(**kw)


def models_hole(enabled):
    return _hole(enabled=enabled)
