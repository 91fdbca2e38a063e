"""The 1 m rope of Sec. 6.4 holds a knot: laid along a knotted curve (models.rope.rope_along) 3 cm above the table and
its two ends pulled apart by 1 N each, the knot tightens and holds (self-contact between non-adjacent links); with the
rope's self-contact filtered out the same pull slides it apart.  The knot verification (leafsystems.deformable.knots)
reads the simulated link centres."""
import numpy as np
import pytest
from pydrake.geometry import CollisionFilterDeclaration
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.plant import AddMultibodyPlant, ExternallyAppliedSpatialForce, MultibodyPlantConfig
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantValueSource, ConstantVectorSource
from pydrake.common.value import AbstractValue

from leafsystems.deformable.knots import knot_type
from models.rope import RopeSpec, add_rope, add_table, rope_along
from models.rope_shapes import chain_along, open_knot_curve

# loose knots in the 1 m rope with 14-20 cm free ends, strands about a rope diameter apart: (size, lift, tail)
KNOTS = {"trefoil": (0.018, 2.5, 0.15), "figure_eight": (0.011, 3.0, 0.2)}


def _pulled_knot(kind, self_contact=True, pull=1.0):
    """The rope laid along ``kind`` 3 cm above the table, its end links pulled apart by ``pull`` N each (horizontal,
    along the line between them at the start)."""
    size, lift, tail = KNOTS[kind]
    b = DiagramBuilder()
    plant, sg = AddMultibodyPlant(MultibodyPlantConfig(time_step=1e-3, discrete_contact_approximation="sap"), b)
    add_table(plant, size=(1.6, 1.2))
    spec = RopeSpec(n_links=50, bending_stiffness=0.005)
    rope = add_rope(plant, spec, scene_graph=sg)
    plant.Finalize()
    if not self_contact:
        links = plant.CollectRegisteredGeometries(rope.links)
        sg.collision_filter_manager().Apply(CollisionFilterDeclaration().ExcludeWithin(links))
    J = chain_along(open_knot_curve(kind, size, tail, lift=lift) + [0.0, 0.0, spec.radius + 0.03], spec.link_length,
                    spec.n_links)
    C = 0.5 * (J[1:] + J[:-1])
    forces = []
    for n in (0, spec.n_links - 1):
        u = C[n] - C[spec.n_links - 1 - n]
        u[2] = 0.0
        f = ExternallyAppliedSpatialForce()
        f.body_index = rope.links[n].index()
        f.p_BoBq_B = np.zeros(3)
        f.F_Bq_W = SpatialForce(np.zeros(3), pull * u / np.linalg.norm(u))
        forces.append(f)
    src = b.AddSystem(ConstantValueSource(AbstractValue.Make(forces)))
    b.Connect(src.get_output_port(), plant.get_applied_spatial_force_input_port())
    zeros = b.AddSystem(ConstantVectorSource(np.zeros(2 * plant.num_actuated_dofs(rope.instance))))
    b.Connect(zeros.get_output_port(), plant.get_desired_state_input_port(rope.instance))
    sim = Simulator(b.Build())
    ctx = plant.GetMyMutableContextFromRoot(sim.get_mutable_context())
    rope_along(plant, ctx, rope, J)
    return sim, plant, ctx, rope, J


@pytest.mark.parametrize("kind", sorted(KNOTS))
def test_a_knot_pulled_tight_on_the_table_holds(kind):
    sim, plant, ctx, rope, J = _pulled_knot(kind)
    C0 = rope.link_centres(plant, ctx)
    np.testing.assert_allclose(C0, 0.5 * (J[1:] + J[:-1]), atol=2e-3)  # laid where asked
    name, _, agreement = knot_type(C0)
    assert name == kind and agreement >= 0.8
    sim.AdvanceTo(0.6)
    C = rope.link_centres(plant, ctx)
    assert C[:, 2].min() < rope.spec.radius + 0.002  # on the table
    assert np.linalg.norm(C[0] - C[-1]) > 0.5  # the ends were pulled apart
    name, _, agreement = knot_type(C)
    assert name == kind and agreement >= 0.8


def test_without_self_contact_the_pull_slides_the_knot_apart():
    sim, plant, ctx, rope, _ = _pulled_knot("trefoil", self_contact=False)
    sim.AdvanceTo(0.6)
    C = rope.link_centres(plant, ctx)
    assert np.linalg.norm(C[0] - C[-1]) > 0.9  # nearly straight: 1 m of rope
    assert knot_type(C)[0] == "unknot"


def test_bad_inputs():
    sim, plant, ctx, rope, J = _pulled_knot("trefoil", pull=0.0)
    with pytest.raises(ValueError, match="joints_W"):
        rope_along(plant, ctx, rope, J[:-1])
    with pytest.raises(ValueError, match="too short"):
        chain_along(J[:5], 0.02, 50)
    with pytest.raises(ValueError, match="kind"):
        open_knot_curve("granny", 0.02, 0.1)
