"""Reads a scenario's ``replay.html`` (Meshcat's ``StaticHtml()``) back into its Meshcat commands, and checks it.

The page embeds each command as ``fetch("data:application/octet-binary;base64,...")``; the payload is a msgpack map
with a ``"type"`` ("set_object", "set_transform", "set_property", "set_animation", "set_target", ...).  msgpack is read
with ``umsgpack`` (u-msgpack-python, installed with the project's ``meshcat`` dependency).
"""
from __future__ import annotations

import base64
import re
from dataclasses import dataclass, field
from pathlib import Path

import umsgpack

__all__ = ["Replay", "read_replay", "check_replay"]

_PAYLOAD = re.compile(r'fetch\("data:application/octet-binary;base64,([A-Za-z0-9+/=]*)"\)')


@dataclass
class Replay:
    """The commands of one replay and what the checks need of them."""

    commands: list[dict]
    # animated path -> the largest number of keyframes of any of its tracks
    keyframes: dict[str, int] = field(default_factory=dict)
    # the camera's target and position in Drake's z-up world (None: the page never set them)
    camera_target: tuple | None = None
    camera_position: tuple | None = None

    def types(self) -> set[str]:
        return {c.get("type") for c in self.commands}

    def animated(self, name: str, min_keyframes: int = 2) -> list[str]:
        """The animated paths containing ``name`` (case-insensitive) with ≥ ``min_keyframes`` keyframes."""
        return [p for p, n in self.keyframes.items() if name.lower() in p.lower() and n >= min_keyframes]


def _z_up(v) -> tuple:
    """Meshcat's y-up three.js coordinates (x, z, -y) back to Drake's z-up world (x, y, z)."""
    return (float(v[0]), -float(v[2]), float(v[1]))


def read_replay(path) -> Replay:
    """Decodes every embedded command of the page at ``path``."""
    html = Path(path).read_text()
    commands = [umsgpack.unpackb(base64.b64decode(p)) for p in _PAYLOAD.findall(html)]
    replay = Replay([c for c in commands if isinstance(c, dict)])
    for c in replay.commands:
        kind = c.get("type")
        if kind == "set_animation":
            for anim in c.get("animations", []):
                n = max((len(t.get("keys", [])) for t in anim.get("clip", {}).get("tracks", [])), default=0)
                p = anim.get("path", "")
                replay.keyframes[p] = max(n, replay.keyframes.get(p, 0))
        elif kind == "set_target":
            replay.camera_target = _z_up(c["value"])
        elif (kind == "set_property" and c.get("path", "").startswith("/Cameras/default")
              and c.get("property") == "position"):
            replay.camera_position = _z_up(c["value"])
    return replay


def check_replay(path, bodies, min_keyframes: int = 2) -> Replay:
    """Asserts that the page at ``path`` holds an animation (a ``set_animation`` command) whose tracks move, for each
    name in ``bodies``, some path containing it with ≥ ``min_keyframes`` keyframes, and that it sets the camera
    (``set_target`` or the position of ``/Cameras/default``).  Returns the decoded :class:`Replay`."""
    replay = read_replay(path)
    assert replay.commands, f"{path}: no Meshcat command in the page"
    assert "set_animation" in replay.types(), f"{path}: no animation (types: {sorted(map(str, replay.types()))})"
    for name in bodies:
        assert replay.animated(name, min_keyframes), (
            f"{path}: no animated path containing {name!r} with >= {min_keyframes} keyframes "
            f"(animated: {sorted(replay.keyframes)[:20]})")
    assert replay.camera_target is not None or replay.camera_position is not None, f"{path}: the camera is never set"
    return replay
