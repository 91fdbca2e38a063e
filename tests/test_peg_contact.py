"""The peg's rounded edge break at the hole's chamfer–bore junction: every point-contact normal lies between the
bore wall's and the chamfer's (n_z ∈ [0, cos 45°]) — the sharp cylinder's rim does not (FCL's corner-on-edge normals)."""
import numpy as np
import pytest
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.common.eigen_geometry import AngleAxis
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.systems.framework import DiagramBuilder

from models.testbed import HoleSpec, PegSpec, add_ft_sensor, add_hole_block, add_peg, peg_vertices

CHAMFER_NZ = np.cos(np.pi / 4)


def _normals(spec: PegSpec, tilts_deg=(0.5, 2.0, 5.0), dirs_deg=(0.0, 90.0, 180.0), n: int = 8) -> np.ndarray:
    """|n_z| of every point contact while the peg's rim point at full radius is swept across the junction."""
    b = DiagramBuilder()
    plant, sg = AddMultibodyPlantSceneGraph(b, 0.0)
    hole = HoleSpec(base_height=0.0)
    add_hole_block(plant, plant.AddModelInstance("hole"), RigidTransform(), spec=hole)
    tool = plant.AddModelInstance("tool")
    sensor = plant.AddRigidBody("free", tool)  # a free body carrying the peg (no arm needed)
    body, _, tcp = add_peg(plant, add_ft_sensor(plant, sensor.body_frame(), tool), tool, spec=spec)
    plant.Finalize()
    d = b.Build()
    ctx = d.CreateDefaultContext()
    pc, sgc = plant.GetMyMutableContextFromRoot(ctx), sg.GetMyContextFromRoot(ctx)
    X_FT = tcp.CalcPose(pc, sensor.body_frame())  # the TCP in the free body's frame
    R_hole, r = (PegSpec().diameter + hole.clearance) / 2, spec.diameter / 2
    # TCP z points into the hole (down); the rim point at full radius sits edge_radius above the end face
    R_down = RotationMatrix.MakeXRotation(np.pi)
    out = []
    for tilt in tilts_deg:
        for d_az in dirs_deg:
            axis = np.array([np.cos(np.radians(d_az)), np.sin(np.radians(d_az)), 0.0])
            R_WT = RotationMatrix(AngleAxis(np.radians(tilt), axis)) @ R_down
            # the first point at full radius: the side's tangent point above the rounded (chamfer) edge; z_T points down
            rim_height = spec.tip_chamfer + spec.edge_radius * np.tan(np.pi / 8) if spec.tip_chamfer > 0 \
                else spec.edge_radius
            rim = R_WT.multiply(np.array([-r, 0.0, -rim_height]))
            for dr in np.linspace(-2e-6, 15e-6, n):
                for dz in np.linspace(-60e-6 - spec.edge_radius, 60e-6 + spec.edge_radius, n):
                    p_WT = np.array([-(R_hole + dr), 0.0, -hole.chamfer + dz]) - rim
                    plant.SetFreeBodyPose(pc, sensor, RigidTransform(R_WT, p_WT) @ X_FT.inverse())
                    q = sg.get_query_output_port().Eval(sgc)
                    out += [abs(pp.nhat_BA_W[2]) for pp in q.ComputePointPairPenetration()]
    return np.array(out)


ROUNDED = PegSpec(edge_radius=3e-4)


def test_rounded_rim_normals_stay_between_bore_and_chamfer():
    nz = _normals(ROUNDED)
    assert len(nz) > 1000  # the sweep does touch the junction
    assert nz.max() <= CHAMFER_NZ + 1e-3, f"a contact normal steeper than the chamfer: n_z = {nz.max():.3f}"


def test_chamfered_tip_normals_stay_between_bore_and_chamfer():
    """The Ch. 3 peg: a 1 mm × 45° tip chamfer with both its edges rounded."""
    nz = _normals(PegSpec(edge_radius=3e-4, tip_chamfer=1e-3))
    assert len(nz) > 1000
    assert nz.max() <= CHAMFER_NZ + 1e-3, f"a contact normal steeper than the chamfer: n_z = {nz.max():.3f}"


def test_the_sweep_catches_the_sharp_rims_ledge():
    """The same sweep with the sharp cylinder finds the corner-on-edge artefact (so the test above can fail)."""
    nz = _normals(PegSpec(edge_radius=0.0))
    assert nz.max() > 0.85


def test_peg_polytope_profile():
    spec = ROUNDED
    V = peg_vertices(spec)
    r = spec.diameter / 2
    radius = np.hypot(V[:, 0], V[:, 1])
    assert np.isclose(radius.max(), r / np.cos(np.pi / spec.facets)) and V[:, 2].min() == 0.0
    assert np.isclose(V[:, 2].max(), spec.length)
    tip = V[np.isclose(V[:, 2], 0.0)]
    assert np.isclose(np.hypot(tip[:, 0], tip[:, 1]).max(), (r - spec.edge_radius) / np.cos(np.pi / spec.facets))
    with pytest.raises(ValueError, match="edge_radius"):
        peg_vertices(PegSpec(edge_radius=0.02))
    with pytest.raises(ValueError, match="edge_radius"):
        peg_vertices(PegSpec())  # the sharp cylinder has no polytope
