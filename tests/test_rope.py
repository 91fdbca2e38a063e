"""The procedural rope: settles on a table, keeps its link lengths, restores its bends, measures tension."""
import dataclasses

import numpy as np
import pytest
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from models.rope import SHORT_ROPE, RopeSpec, add_rope, add_table, straight_rope_pose


def _build(spec, table=True):
    b = DiagramBuilder()
    plant, sg = AddMultibodyPlant(MultibodyPlantConfig(time_step=1e-3, discrete_contact_approximation="sap"), b)
    if table:
        add_table(plant)
    h = add_rope(plant, spec, scene_graph=sg)
    plant.Finalize()
    d = b.Build()
    ctx = d.CreateDefaultContext()
    pc = plant.GetMyContextFromRoot(ctx)
    plant.get_desired_state_input_port(h.instance).FixValue(pc, np.zeros(2 * plant.num_actuated_dofs(h.instance)))
    return d, plant, h, ctx, pc


def test_rope_settles_on_table_and_keeps_link_lengths():
    spec = RopeSpec(n_links=20)
    d, plant, h, ctx, pc = _build(spec)
    straight_rope_pose(plant, pc, h, [-0.2, 0.0, 0.02], heading=0.3)
    rng = np.random.default_rng(0)
    for j in h.bend_joints[::2]:
        j.set_angle(pc, rng.uniform(-0.15, 0.15))
    Simulator(d, ctx).AdvanceTo(1.0)
    X = h.link_centres(plant, pc)
    assert np.all(np.isfinite(X))
    # resting on the table: centres one radius above it (point-contact penetration is sub-mm)
    np.testing.assert_allclose(X[:, 2], spec.radius, atol=1e-3)
    # centre spacing = link length, up to the bend: |c_n+1 - c_n| = L cos(θ/2) for a bend θ between them
    m = h.measure(plant, pc)
    assert m.gap.max() < 1e-9
    spacing = np.linalg.norm(np.diff(X, axis=0), axis=1)
    assert np.all(spacing <= spec.link_length + 1e-9) and np.all(spacing > 0.99 * spec.link_length)


def test_bending_stiffness_restores_a_bent_rope():
    spec = RopeSpec(n_links=10)
    d, plant, h, ctx, pc = _build(spec, table=False)
    plant.mutable_gravity_field().set_gravity_vector([0.0, 0.0, 0.0])
    straight_rope_pose(plant, pc, h, [0.0, 0.0, 0.5])
    h.bend_joints[8].set_angle(pc, 0.4)
    h.bend_joints[9].set_angle(pc, -0.3)
    Simulator(d, ctx).AdvanceTo(1.0)
    angles = np.array([j.get_angle(pc) for j in h.bend_joints])
    assert np.abs(angles).max() < 0.01 * 0.4


@pytest.mark.parametrize("limit", [20.0, 0.3])
def test_hanging_rope_tension_is_the_weight_below(limit):
    spec = dataclasses.replace(SHORT_ROPE, driven_end=True, tension_limit=limit)
    d, plant, h, ctx, pc = _build(spec, table=False)
    plant.get_desired_state_input_port(h.driver_instance).FixValue(pc, np.r_[0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
    straight_rope_pose(plant, pc, h, [0.0, 0.0, 1.0])
    plant.GetJointByName("rope_hold_y").set_angle(pc, np.pi / 2)  # link x axis pointing down
    Simulator(d, ctx).AdvanceTo(0.5)
    m = h.measure(plant, pc)
    g = 9.81
    link_mass = h.links[0].default_mass()
    mid_mass = h.intermediates[0].default_mass()
    n_below = np.arange(spec.n_links - 1, 0, -1)  # links carried by joint n -> n+1: n+1 ... N-1
    expected = g * (n_below * link_mass + (n_below - 1) * mid_mass)
    np.testing.assert_allclose(m.tension, expected, rtol=1e-3)
    assert m.broken == (expected.max() > limit)  # 0.3 N is below the top joint's 0.6 N: a break


def test_bad_spec_raises():
    with pytest.raises(ValueError, match="n_links"):
        RopeSpec(n_links=1).validate()
    with pytest.raises(ValueError, match="radius"):
        RopeSpec(radius=-1.0).validate()
