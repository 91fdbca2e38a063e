"""The analogy-learning loop of Fig. 4.2: remind the most similar past scene, transfer its action, or fall back.

A memory holds entries (scene point set, action, metadata).  For a new scene, :meth:`AnalogyMemory.remind` finds
the most similar entry by the similarity η of Eq. (6.2) (:mod:`leafsystems.registration.similarity`, computed by SPR)
and returns it with its :class:`~leafsystems.registration.params.SprResult`; :meth:`AnalogyMemory.transfer` maps the
entry's action through T:

* points p ↦ T(p)                                                        Eq. (5.3)
* poses (p, R) ↦ (T(p), orth(J_T(p) R)), orth(A) = U Vᵀ of A = U Σ Vᵀ    Eqs. (5.3)-(5.5), (6.5), (7.2)
* pose trajectories: the same, pose by pose

:meth:`AnalogyMemory.act` closes the loop: below the threshold (default η < 0.8, as in Sec. 6.4) there is "no
analogy", the fallback (a demonstration) is called, and its action is stored with the scene.

An :class:`Action` is a pair of name → array mappings: ``points[name]`` (K, D) and ``poses[name]`` (K, D+1, D+1)
homogeneous transforms (a pose trajectory is a (T, D+1, D+1) sequence).  All arrays are in the scene's frame.
"""
from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

from leafsystems.common import io
from leafsystems.registration.params import SprParams, SprResult
from leafsystems.registration.spr import register
from leafsystems.registration.similarity import similarity, similarity_from_result
from leafsystems.registration.transfer import transfer_poses

__all__ = ["Action", "AnalogyEntry", "Reminder", "Outcome", "AnalogyMemory", "shape_descriptor", "analogy_spr_params"]

_INDEX_FMT = "skill-learning/analogy-memory/v1"
_ENTRY_FMT = "skill-learning/analogy-entry/v1"


@dataclass
class Action:
    """What was done in a scene: named point sets (K, D) and named pose sequences (K, D+1, D+1)."""

    points: dict[str, np.ndarray] = field(default_factory=dict)
    poses: dict[str, np.ndarray] = field(default_factory=dict)

    def validated(self, D: int) -> "Action":
        """A float copy, checked against the scene dimension D (``ValueError`` naming the bad array)."""
        pts, poses = {}, {}
        for name, a in self.points.items():
            a = np.asarray(a, dtype=float)
            if a.ndim != 2 or a.shape[1] != D or not np.all(np.isfinite(a)):
                raise ValueError(f"action.points[{name!r}] must be a finite (K, {D}) array, got shape {a.shape}")
            pts[_check_name(name)] = a
        for name, a in self.poses.items():
            a = np.asarray(a, dtype=float)
            if a.ndim != 3 or a.shape[1:] != (D + 1, D + 1) or not np.all(np.isfinite(a)):
                raise ValueError(f"action.poses[{name!r}] must be a finite (K, {D + 1}, {D + 1}) array of "
                                 f"homogeneous transforms, got shape {a.shape}")
            R = a[:, :D, :D]
            if np.abs(R @ np.transpose(R, (0, 2, 1)) - np.eye(D)).max(initial=0.0) > 1e-6:
                raise ValueError(f"action.poses[{name!r}]: rotation blocks are not orthonormal")
            if np.abs(a[:, D] - np.eye(D + 1)[D]).max(initial=0.0) > 0.0:
                raise ValueError(f"action.poses[{name!r}]: the last row of a homogeneous transform must be [0 ... 0 1]")
            poses[_check_name(name)] = a
        return Action(pts, poses)


def analogy_spr_params() -> SprParams:
    """The analogy loop's SPR: ``SprParams()`` with the outlier weight fixed at μ = 0.1 (``estimate_w=False``): an
    estimated μ explains the unmatched part of an unlike scene as outliers, so η rose above the threshold for
    scenes that have no analogy."""
    return SprParams(estimate_w=False)


def _check_name(name) -> str:
    if not isinstance(name, str) or not name or "/" in name:
        raise ValueError(f"action array names must be non-empty strings without '/', got {name!r}")
    return name


@dataclass
class AnalogyEntry:
    """One memory entry: a scene point set (N, D), its action and JSON-serialisable metadata."""

    scene: np.ndarray
    action: Action
    metadata: dict = field(default_factory=dict)


@dataclass
class Reminder:
    """The result of :meth:`AnalogyMemory.remind`: the most similar entry, its η and the registration onto the scene."""

    index: int
    entry: AnalogyEntry
    eta: float
    result: SprResult


@dataclass
class Outcome:
    """The result of :meth:`AnalogyMemory.act`.

    ``analogy`` is False when no entry reached the threshold and the fallback's action was used (and stored);
    ``reminder`` is the best match found (None for an empty memory).
    """

    action: Action
    analogy: bool
    index: int
    reminder: Reminder | None


def shape_descriptor(X: np.ndarray, bins: int = 24, max_points: int = 400) -> np.ndarray:
    """A cheap similarity-invariant descriptor: the D2 shape distribution (Osada et al. 2002).

    The histogram of pairwise distances of the set normalised to zero mean and unit total variance, over
    [0, 4), normalised to sum one; sets larger than ``max_points`` are subsampled deterministically.
    """
    X = np.asarray(X, dtype=float)
    if len(X) > max_points:
        X = X[np.linspace(0, len(X) - 1, max_points).astype(int)]
    Xc = X - X.mean(axis=0)
    s = math.sqrt(np.mean(np.sum(Xc**2, axis=1)))
    d = np.linalg.norm(Xc[:, None, :] - Xc[None, :, :], axis=-1)[np.triu_indices(len(X), 1)] / max(s, 1e-12)
    h = np.histogram(np.minimum(d, 4.0 - 1e-9), bins=bins, range=(0.0, 4.0))[0].astype(float)
    return h / max(h.sum(), 1.0)


class AnalogyMemory:
    """A memory of (scene, action, metadata) entries with the remind/transfer loop of Fig. 4.2.

    Reminding over many entries first ranks them by the L1 distance of :func:`shape_descriptor` (the D2
    distribution of pairwise distances): it is invariant to the translation, rotation and scale that SPR's
    normalisation and smooth warp absorb, costs O(n²) per scene with no registration, and changes gradually with
    non-rigid deformation, so similar scenes rank near the top.  Only the best ``shortlist`` entries (default 3)
    are registered by SPR (both ways, see :meth:`remind`) and compared by η (6.2); reminding thus costs a bounded
    number of registrations however large the memory grows.

    Parameters
    ----------
    params : SprParams for every registration (default :func:`analogy_spr_params`: ``SprParams()`` with μ fixed).
    threshold : η below which there is no analogy (default 0.8, Sec. 6.4).
    shortlist : number of entries registered per reminding (≥ 1).
    """

    def __init__(self, params: SprParams | None = None, threshold: float = 0.8, shortlist: int = 3):
        self.params = analogy_spr_params() if params is None else params
        self.params.validate()
        if not (isinstance(threshold, (int, float)) and 0.0 <= threshold <= 1.0):
            raise ValueError(f"threshold must be in [0, 1], got {threshold!r}")
        if not (isinstance(shortlist, int) and shortlist >= 1):
            raise ValueError(f"shortlist must be an integer >= 1, got {shortlist!r}")
        self.threshold = float(threshold)
        self.shortlist = shortlist
        self.entries: list[AnalogyEntry] = []
        self._descriptors: list[np.ndarray] = []

    def __len__(self) -> int:
        return len(self.entries)

    def _scene(self, scene, name="scene") -> np.ndarray:
        scene = np.asarray(scene, dtype=float)
        if scene.ndim != 2 or scene.shape[1] not in (2, 3):
            raise ValueError(f"{name} must be an (N, D) array with D = 2 or 3, got shape {scene.shape}")
        if not np.all(np.isfinite(scene)):
            raise ValueError(f"{name} contains NaN or inf")
        if self.entries and scene.shape[1] != self.entries[0].scene.shape[1]:
            raise ValueError(f"{name} has D = {scene.shape[1]}, the memory holds D = {self.entries[0].scene.shape[1]}")
        if len(scene) < self.params.k + 1:
            raise ValueError(f"{name} needs at least k + 1 = {self.params.k + 1} points, got {len(scene)}")
        return scene

    def add(self, scene: np.ndarray, action: Action, metadata: Mapping[str, Any] | None = None) -> int:
        """Stores an entry and returns its index.  ``metadata`` must be JSON-serialisable."""
        scene = self._scene(scene)
        if not isinstance(action, Action):
            raise ValueError(f"action must be an Action, got {type(action).__name__}")
        metadata = dict(metadata or {})
        try:
            json.dumps(metadata)
        except TypeError as e:
            raise ValueError(f"metadata must be JSON-serialisable ({e})") from e
        self.entries.append(AnalogyEntry(scene.copy(), action.validated(scene.shape[1]), metadata))
        self._descriptors.append(shape_descriptor(scene))
        return len(self.entries) - 1

    def remind(self, scene: np.ndarray) -> Reminder | None:
        """The most similar entry by η (6.2) among the descriptor shortlist, or None for an empty memory.

        Each shortlisted entry's scene is registered onto ``scene`` (source: the entry, target: the new scene; this
        is the returned ``result``), and η is the smaller of η(entry → scene) and η(scene → entry).  (6.2) is
        one-sided: a smooth warp can fold a closed contour onto an open stroke and explain every stroke point,
        while the reverse registration cannot cover the contour — the same reason (5.7) symmetrises (5.6).
        """
        scene = self._scene(scene)
        if not self.entries:
            return None
        desc = shape_descriptor(scene)
        dist = np.array([np.abs(d - desc).sum() for d in self._descriptors])
        best = None
        for i in np.argsort(dist, kind="stable")[: self.shortlist]:
            res = register(self.entries[i].scene, scene, self.params)
            eta = min(similarity_from_result(res, scene), similarity(scene, self.entries[i].scene, self.params))
            if best is None or eta > best.eta:
                best = Reminder(int(i), self.entries[i], eta, res)
        return best

    def transfer(self, action: Action, result: SprResult) -> Action:
        """Maps ``action`` through T of ``result``: points by (5.3), poses by (5.3)-(5.5), pose by pose."""
        action = action.validated(result.X_warped.shape[1])
        return Action(
            points={k: result.transform(v) if len(v) else v.copy() for k, v in action.points.items()},
            poses={k: transfer_poses(result, v) for k, v in action.poses.items()},
        )

    def act(self, scene: np.ndarray, fallback: Callable[[np.ndarray], Action],
            metadata: Mapping[str, Any] | None = None) -> Outcome:
        """Fig. 4.2: remind; if η ≥ threshold transfer the action, else call ``fallback(scene)`` and store it."""
        scene = self._scene(scene)
        rem = self.remind(scene)
        if rem is not None and rem.eta >= self.threshold:
            return Outcome(self.transfer(rem.entry.action, rem.result), True, rem.index, rem)
        action = fallback(scene)
        index = self.add(scene, action, metadata)
        return Outcome(self.entries[index].action, False, index, rem)

    # ------------------------------------------------------------------------------------------------ persistence

    def save(self, folder: str | Path) -> None:
        """Writes the memory to ``folder``: one ``entry_NNNN.npz`` per entry and ``index.json`` (all atomic).

        The index is written last, so a crash mid-save leaves the previous index (and its entries) readable.
        """
        folder = Path(folder)
        files = []
        for i, e in enumerate(self.entries):
            name = f"entry_{i:04d}.npz"
            arrays = {"scene": e.scene}
            arrays.update({f"points/{k}": v for k, v in e.action.points.items()})
            arrays.update({f"poses/{k}": v for k, v in e.action.poses.items()})
            io.atomic_save_npz(folder / name, _ENTRY_FMT, **arrays)
            files.append({"file": name, "metadata": e.metadata})
        io.atomic_write_json(folder / "index.json", {
            "threshold": self.threshold, "shortlist": self.shortlist,
            "params": dataclasses.asdict(self.params), "entries": files,
        }, fmt=_INDEX_FMT)

    @classmethod
    def load(cls, folder: str | Path) -> "AnalogyMemory":
        """Reads a memory written by :meth:`save`; refuses foreign or malformed files with ``ValueError``."""
        folder = Path(folder)
        index = io.read_json(folder / "index.json", fmt=_INDEX_FMT)
        try:
            field_names = {f.name for f in dataclasses.fields(SprParams)}
            unknown = set(index["params"]) - field_names
            if unknown:
                raise ValueError(f"unknown SprParams fields {sorted(unknown)}")
            mem = cls(SprParams(**index["params"]), float(index["threshold"]), int(index["shortlist"]))
            entries = index["entries"]
        except (KeyError, TypeError) as e:
            raise ValueError(f"{folder / 'index.json'}: malformed analogy index ({e!r})") from e
        for item in entries:
            fname = item.get("file") if isinstance(item, dict) else None
            if not isinstance(fname, str) or Path(fname).name != fname or not fname.endswith(".npz"):
                raise ValueError(f"{folder / 'index.json'}: bad entry file name {fname!r}")
            arrays = io.load_npz(folder / fname, _ENTRY_FMT)
            if "scene" not in arrays:
                raise ValueError(f"{folder / fname}: no 'scene' array")
            action = Action()
            for key, v in arrays.items():
                kind, _, name = key.partition("/")
                if key == "scene":
                    continue
                if kind == "points":
                    action.points[name] = v
                elif kind == "poses":
                    action.poses[name] = v
                else:
                    raise ValueError(f"{folder / fname}: unexpected array {key!r}")
            mem.add(arrays["scene"], action, item.get("metadata", {}))
        return mem
