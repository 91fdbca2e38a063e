"""Grasping a rope link with the gripper by a weld constraint (models.rope, diagrams.rope_station): the grasped link
follows the gripper, a release lets it fall, the jaws close on air when no link is in reach."""
import numpy as np
import pytest
from pydrake.math import RigidTransform
from pydrake.systems.analysis import Simulator

from diagrams.rope_station import RopeStationConfig, make_rope_station
from models.rope import grasp_nearest_link, grasped_link, release_grasp, straight_rope_pose


def _world():
    """One gripper arm at home; a straight rope whose link 10 centre sits at the grasp point, on the table."""
    cfg = RopeStationConfig(camera=False, table_height=0.3465)
    cfg.station.arms = 1
    diagram, world = make_rope_station(cfg)
    sim = Simulator(diagram)
    ctx = sim.get_mutable_context()
    plant = world.plant
    pc = plant.GetMyMutableContextFromRoot(ctx)
    world.reset(pc)
    w = world.welds["fanuc"]
    p_WP = w.p_WP(plant, pc)
    u = world.tcp["fanuc"].CalcPoseInWorld(pc).rotation().matrix()[:, 1]  # the link's x goes along T.y
    L = world.rope.spec.link_length
    straight_rope_pose(plant, pc, world.rope, p_WP - 10.5 * L * u, heading=float(np.arctan2(u[1], u[0])))
    for port in ("twist_command", "wrench_command", "compliance"):
        diagram.GetInputPort(f"fanuc.{port}").FixValue(ctx, np.zeros(6))
    return diagram, world, sim, ctx, pc, w


def test_grasped_link_follows_the_gripper_and_falls_when_released():
    diagram, world, sim, ctx, pc, w = _world()
    plant = world.plant
    assert grasped_link(plant, pc, w) is None
    assert grasp_nearest_link(plant, pc, w) == 10
    assert grasped_link(plant, pc, w) == 10
    link = world.rope.links[10]
    z0 = plant.EvalBodyPoseInWorld(pc, link).translation()[2]
    R_WT = world.tcp["fanuc"].CalcPoseInWorld(pc).rotation().matrix()
    v_W = np.array([0.03, 0.02, 0.06])  # up and sideways, m/s
    diagram.GetInputPort("fanuc.twist_command").FixValue(ctx, np.r_[np.zeros(3), R_WT.T @ v_W])
    errors = []
    for t in np.arange(0.1, 1.41, 0.1):
        if t > 1.0:  # stop and let the rope settle
            diagram.GetInputPort("fanuc.twist_command").FixValue(ctx, np.zeros(6))
        sim.AdvanceTo(t)
        errors.append(np.linalg.norm(plant.EvalBodyPoseInWorld(pc, link).translation() - w.p_WP(plant, pc)))
    p_link = plant.EvalBodyPoseInWorld(pc, link).translation()
    assert p_link[2] - z0 > 0.05  # lifted by the gripper (commanded 6 cm)
    assert max(errors) < 1e-3  # held at the grasp point throughout (the weld's violation)
    assert np.all(world.rope.link_centres(plant, pc)[:, 2] > world.config.table_height + 0.01)  # all of it lifted
    m = world.rope.measure(plant, pc)
    assert np.all(m.tension > 0) and np.all(m.tension < 1.0) and not m.broken
    # Second computation: the whole rope hangs from the weld, so the F/T sensor (gravity-compensated for the
    # gripper) reads the rope's weight.
    rope_mass = sum(plant.get_body(b).default_mass() for b in plant.GetBodyIndices(world.rope.instance))
    f = diagram.GetOutputPort("ft.wrench_tcp").Eval(ctx)[3:]
    assert np.linalg.norm(f) == pytest.approx(rope_mass * 9.81, rel=0.05)
    # open the jaws: the link falls back to the table
    release_grasp(plant, pc, w)
    sim.AdvanceTo(2.0)
    z = plant.EvalBodyPoseInWorld(pc, link).translation()[2]
    assert z < z0 + 0.01
    assert np.linalg.norm(plant.EvalBodyPoseInWorld(pc, link).translation() - w.p_WP(plant, pc)) > 0.04


def test_jaws_close_on_air_out_of_reach():
    diagram, world, sim, ctx, pc, w = _world()
    plant = world.plant
    with pytest.raises(ValueError, match="capture_distance"):
        grasp_nearest_link(plant, pc, w, capture_distance=-1.0)
    X0 = plant.GetFreeBodyPose(pc, world.rope.links[0])
    plant.SetFreeBodyPose(pc, world.rope.links[0], RigidTransform(X0.rotation(), X0.translation() + [0.03, 0.0, 0.0]))
    assert grasp_nearest_link(plant, pc, w) is None  # 3 cm away, capture 1.5 cm
    assert grasped_link(plant, pc, w) is None
    assert grasp_nearest_link(plant, pc, w, capture_distance=0.04) == 10
