"""Models of the station: the FANUC LR Mate 200iD/7L (``fanuc_lrmate200id7l.urdf``) and procedural testbed parts.

The folder is a ROS package (``package.xml``, name ``skill_learning_models``); files are referenced as
``package://skill_learning_models/FILE``, never by working-directory paths.
"""
from __future__ import annotations

from pathlib import Path

from pydrake.math import RigidTransform
from pydrake.multibody.parsing import Parser
from pydrake.multibody.tree import ModelInstanceIndex

from models.testbed import (
    FtSensorSpec,
    HoleSpec,
    PegSpec,
    add_ft_sensor,
    add_gripper,
    add_hole_block,
    add_peg,
    hole_segment_vertices,
)

__all__ = [
    "MODELS_DIR", "PACKAGE_NAME", "FANUC_URL", "FANUC_JOINTS", "add_fanuc", "add_package", "FtSensorSpec", "HoleSpec",
    "PegSpec", "add_ft_sensor", "add_gripper", "add_hole_block", "add_peg", "hole_segment_vertices",
]

MODELS_DIR = Path(__file__).resolve().parent
PACKAGE_NAME = "skill_learning_models"
FANUC_URL = f"package://{PACKAGE_NAME}/fanuc_lrmate200id7l.urdf"
FANUC_JOINTS = tuple(f"joint_{i}" for i in range(1, 7))


def add_package(parser: Parser) -> None:
    """Registers this folder as ``package://skill_learning_models`` with ``parser`` (idempotent)."""
    package_map = parser.package_map()
    if not package_map.Contains(PACKAGE_NAME):
        package_map.Add(PACKAGE_NAME, str(MODELS_DIR))


def add_fanuc(plant, name: str = "fanuc", X_WB: RigidTransform = RigidTransform()) -> ModelInstanceIndex:
    """Adds a FANUC LR Mate 200iD/7L named ``name`` and welds its ``base_link`` to the world at ``X_WB``.

    Frames of interest: bodies ``base_link``, ``link_1`` … ``link_6``; frames ``flange`` (origin of link_6) and
    ``tool0`` (flange rotated by rpy (π, −π/2, 0): tool z points out of the flange).  Each joint has an actuator (the
    URDF gives nonzero efforts), so PD gains can be set on them before ``Finalize()``.
    """
    parser = Parser(plant)
    parser.SetAutoRenaming(True)  # a second arm loads under a fresh name and is renamed below
    add_package(parser)
    (instance,) = parser.AddModels(url=FANUC_URL)
    plant.RenameModelInstance(instance, name)
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("base_link", instance), X_WB)
    return instance
