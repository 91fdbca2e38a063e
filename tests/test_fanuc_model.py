"""The FANUC model against an independent computation from the published table (ROS-Industrial's
lrmate200id7l_macro.xacro and FANUC's description: joint origins, axes, limits, masses)."""
import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.plant import MultibodyPlant

import models

# The published table: joint origin xyz, axis, limits, speed, effort (fanuc_lrmate200id7l.md).
TABLE = [
    ((0, 0, 0.330), (0, 0, 1), -2.967060, 2.967060, 6.457718, 600),
    ((0.050, 0, 0), (0, 1, 0), -1.745329, 2.530727, 5.410521, 600),
    ((0, 0, 0.440), (0, -1, 0), -1.221730, 3.717551, 7.155850, 300),
    ((0, 0, 0.035), (-1, 0, 0), -3.316126, 3.316126, 9.599311, 70),
    ((0.420, 0, 0), (0, -1, 0), -2.181662, 2.181662, 9.512044, 40),
    ((0.080, 0, 0), (-1, 0, 0), -6.283185, 6.283185, 17.453293, 20),
]
MASSES = [5.09, 5.41, 10.9, 2.07, 3.07, 0.428, 0.0129]


def _rot(axis, q):
    """Rodrigues' formula."""
    k = np.asarray(axis, float)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(q) * K + (1 - np.cos(q)) * K @ K


def _fk_table(q):
    """Flange pose in base_link by the product of the table's joint transforms (numpy, no Drake)."""
    T = np.eye(4)
    for (xyz, axis, *_), qi in zip(TABLE, q):
        step = np.eye(4)
        step[:3, :3] = _rot(axis, qi)
        step[:3, 3] = xyz
        T = T @ step
    return T


@pytest.fixture(scope="module")
def arm():
    plant = MultibodyPlant(0.0)
    instance = models.add_fanuc(plant)
    plant.Finalize()
    return plant, instance


def test_flange_at_zero(arm):
    plant, instance = arm
    ctx = plant.CreateDefaultContext()
    X = plant.GetFrameByName("flange").CalcPoseInWorld(ctx)
    np.testing.assert_allclose(X.translation(), [0.550, 0, 0.805], atol=1e-12)
    np.testing.assert_allclose(_fk_table(np.zeros(6))[:3, 3], [0.550, 0, 0.805], atol=1e-12)
    # tool0 = flange rotated by rpy (π, −π/2, 0): tool z out of the flange (along the flange's x at q = 0).
    R_FT = plant.GetFrameByName("tool0").CalcPose(ctx, plant.GetFrameByName("flange")).rotation()
    np.testing.assert_allclose(R_FT.matrix(), RollPitchYaw(np.pi, -np.pi / 2, 0).ToRotationMatrix().matrix(),
                               atol=1e-12)
    np.testing.assert_allclose(R_FT.matrix()[:, 2], [1, 0, 0], atol=1e-12)


def test_forward_kinematics_random_poses(arm):
    plant, instance = arm
    ctx = plant.CreateDefaultContext()
    rng = np.random.default_rng(0)
    lo = np.array([t[2] for t in TABLE])
    hi = np.array([t[3] for t in TABLE])
    flange = plant.GetFrameByName("flange")
    for _ in range(200):
        q = rng.uniform(lo, hi)
        plant.SetPositions(ctx, instance, q)
        X = flange.CalcPoseInWorld(ctx).GetAsMatrix4()
        np.testing.assert_allclose(X, _fk_table(q), atol=1e-12)


def test_limits_and_mass(arm):
    plant, instance = arm
    np.testing.assert_allclose(plant.GetPositionLowerLimits(), [t[2] for t in TABLE])
    np.testing.assert_allclose(plant.GetPositionUpperLimits(), [t[3] for t in TABLE])
    np.testing.assert_allclose(plant.GetVelocityUpperLimits(), [t[4] for t in TABLE])
    for k, joint in enumerate(models.FANUC_JOINTS):
        assert plant.GetJointActuatorByName(joint, instance).effort_limit() == TABLE[k][5]
    ctx = plant.CreateDefaultContext()
    assert plant.CalcTotalMass(ctx, [instance]) == pytest.approx(26.98, abs=0.005)
    assert plant.CalcTotalMass(ctx, [instance]) == pytest.approx(sum(MASSES), rel=1e-12)


def test_second_arm_gets_its_own_name():
    plant = MultibodyPlant(0.0)
    a = models.add_fanuc(plant, "left")
    b = models.add_fanuc(plant, "right", RigidTransform([1.2, 0, 0]))
    plant.Finalize()
    assert plant.GetModelInstanceName(a) == "left" and plant.GetModelInstanceName(b) == "right"
    ctx = plant.CreateDefaultContext()
    p = plant.GetFrameByName("flange", b).CalcPoseInWorld(ctx).translation()
    np.testing.assert_allclose(p, [1.75, 0, 0.805], atol=1e-12)


# The primitive geometry the model had before the meshes (centre, size in the link frame): the boxes were the meshes'
# bounding boxes; link_6's was the Ø40 x 6 mm flange disc along x, centred at x = -3 mm.
OLD_BOXES = {
    "base_link": ((-0.004, 0, 0.0845), (0.198, 0.19, 0.169)),
    "link_1": ((0.0145, 0, -0.048), (0.199, 0.235, 0.224)),
    "link_2": ((-0.0015, 0, 0.2125), (0.135, 0.227, 0.557)),
    "link_3": ((0.00675, -0.0025, 0.017), (0.1635, 0.139, 0.138)),
    "link_4": ((0.2765, 0.0035, 0.007), (0.373, 0.105, 0.114)),
    "link_5": ((0.0155, 0, -0.00025), (0.117, 0.074, 0.0855)),
    "link_6": ((-0.003, 0, 0), (0.006, 0.04, 0.04)),
}
YELLOW, DARK = (0.96, 0.76, 0.13, 1), (0.2, 0.2, 0.2, 1)


def _hull_box_in_body(inspector, geometry_id):
    """Bounding box (lo, hi) in the body frame of the convex hull of a Mesh/Convex geometry."""
    hull = inspector.GetShape(geometry_id).GetConvexHull()
    V = np.array([hull.vertex(i) for i in range(hull.num_vertices())])
    X_BG = inspector.GetPoseInFrame(geometry_id)
    V_B = (X_BG.rotation().matrix() @ V.T).T + X_BG.translation()
    return V_B.min(axis=0), V_B.max(axis=0)


def test_links_have_mesh_visuals_and_one_convex_hull_each():
    from pydrake.geometry import Convex, Mesh, Role
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
    from pydrake.systems.framework import DiagramBuilder

    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step=0.0)
    instance = models.add_fanuc(plant)
    plant.Finalize()
    inspector = scene_graph.model_inspector()
    for b in plant.GetBodyIndices(instance):  # the massless frames flange and tool0 carry no geometry
        if plant.get_body(b).name() not in OLD_BOXES:
            assert not inspector.GetGeometries(plant.GetBodyFrameIdOrThrow(b)), plant.get_body(b).name()
    for link in OLD_BOXES:
        frame = plant.GetBodyFrameIdOrThrow(plant.GetBodyByName(link, instance).index())
        (collision,) = inspector.GetGeometries(frame, Role.kProximity)
        (visual,) = inspector.GetGeometries(frame, Role.kIllustration)
        shape = inspector.GetShape(collision)
        assert isinstance(shape, Convex), (link, shape)
        assert str(shape.source().path()).endswith(f"meshes/fanuc_lrmate200id7l/collision/{link}.obj"), shape.source()
        shape = inspector.GetShape(visual)
        assert type(shape) is Mesh, (link, shape)
        assert str(shape.source().path()).endswith(f"meshes/fanuc_lrmate200id7l/visual/{link}.obj"), shape.source()
        rgba = inspector.GetIllustrationProperties(visual).GetProperty("phong", "diffuse")
        expected = DARK if link in ("base_link", "link_6") else YELLOW
        np.testing.assert_allclose([rgba.r(), rgba.g(), rgba.b(), rgba.a()], expected, err_msg=link)
        # Right mesh on the right link: the hull's bounding box is the old box to within 1 cm on every face
        # (inside it enlarged by 1 cm, and covering it shrunk by 1 cm).
        centre, size = (np.array(v, float) for v in OLD_BOXES[link])
        box_lo, box_hi = centre - size / 2, centre + size / 2
        for geometry in (collision, visual):
            lo, hi = _hull_box_in_body(inspector, geometry)
            assert np.all(lo >= box_lo - 0.01) and np.all(hi <= box_hi + 0.01), (link, lo, hi)
            assert np.all(lo <= box_lo + 0.01) and np.all(hi >= box_hi - 0.01), (link, lo, hi)


def _obj_vertices(path):
    return np.array([line.split()[1:4] for line in open(path) if line.startswith("v ")], float)


def test_collision_hulls_contain_the_visual_meshes_with_few_vertices():
    """Each link's collision hull (models/make_collision_hulls.py) contains every vertex of its visual mesh, and
    has at most 128 vertices (the meshes' own hulls had 193-2,864, which slowed distance queries ~2.5x)."""
    from pydrake.geometry import Role
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
    from pydrake.systems.framework import DiagramBuilder
    from scipy.spatial import ConvexHull

    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step=0.0)
    instance = models.add_fanuc(plant)
    plant.Finalize()
    inspector = scene_graph.model_inspector()
    for link in OLD_BOXES:
        frame = plant.GetBodyFrameIdOrThrow(plant.GetBodyByName(link, instance).index())
        (collision,) = inspector.GetGeometries(frame, Role.kProximity)
        (visual,) = inspector.GetGeometries(frame, Role.kIllustration)
        for g in (collision, visual):  # both at the link frame's origin, so vertices compare in the same frame
            np.testing.assert_allclose(inspector.GetPoseInFrame(g).GetAsMatrix4(), np.eye(4), atol=0, err_msg=link)
        hull_shape = inspector.GetShape(collision)
        assert hull_shape.GetConvexHull().num_vertices() <= 128, (link, hull_shape.GetConvexHull().num_vertices())
        C = _obj_vertices(hull_shape.source().path())
        V = _obj_vertices(inspector.GetShape(visual).source().path())
        assert len(C) <= 128, (link, len(C))
        eq = ConvexHull(C).equations  # n·x + e <= 0 inside, |n| = 1
        outside = (V @ eq[:, :3].T + eq[:, 3]).max()
        assert outside <= 1e-6, (link, outside)
