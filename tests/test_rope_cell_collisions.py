"""The rope cell's collision watch: two arms driven into each other are stopped and the pair named; arms at rest,
or one arm grasping on the table, are not a collision."""
import numpy as np

from diagrams.rope_cell import RopeCell, RopeCellConfig, gripper_pose


def _cell():
    cell = RopeCell(RopeCellConfig(), "line_to_z", None, observe=False)
    _lay_straight(cell)
    return cell


def _lay_straight(cell):
    cell.reset(np.array([0.55, 0.0]), np.zeros(cell.world.rope.spec.n_links))


def test_arms_driven_together_collide_and_stop():
    cell = _cell()
    assert not cell.collided and cell.collision_peak == 0.0  # at rest out of view
    now = {a: cell.world.tcp[a].CalcPoseInWorld(cell.pc).GetAsMatrix4() for a in cell.world.arms}
    left, right = cell.world.arms
    goal = {left: gripper_pose([0.76, 0.0, 0.35], 0.0), right: gripper_pose([0.74, 0.0, 0.35], np.pi)}
    t_before = cell.root.get_time()
    cell._follow({a: np.stack([now[a], goal[a]]) for a in cell.world.arms}, np.array([0.0, 3.0]))
    assert cell.collided and cell.stopped and not cell.broken
    assert cell.collision_peak > cell.cfg.collision_limit
    names = " ".join(cell.collision_pair)
    assert left in names and right in names
    t_stop = cell.root.get_time()
    assert t_stop < t_before + 3.1  # stopped at the collision, not run to the end
    cell.advance(1.0)
    assert cell.root.get_time() == t_stop  # a stopped cell does not move on
    _lay_straight(cell)
    assert not cell.collided and cell.collision_peak == 0.0


def test_one_arm_grasping_is_not_a_collision():
    cell = _cell()
    left = cell.world.arms[0]
    X = cell.truth()
    now = cell.world.tcp[left].CalcPoseInWorld(cell.pc).GetAsMatrix4()
    down = gripper_pose([*X[3, :2], cell.z_grasp], 0.0)
    hold = {a: np.stack([cell.world.tcp[a].CalcPoseInWorld(cell.pc).GetAsMatrix4()] * 2) for a in cell.world.arms}
    hold[left] = np.stack([now, down])
    cell._follow(hold, np.array([0.0, 2.5]))
    assert not cell.collided, cell.collision_pair
    assert np.linalg.norm(cell.world.tcp[left].CalcPoseInWorld(cell.pc).translation() - down[:3, 3]) < 0.01
