"""The Chui–Rangarajan synthetic registration data (fish and Chinese character, 2-D; a folder the caller names,
its ``README.md``): loading one file and the ground-truth correspondences of its samples.

Each file ``{fish,chinese}_{def,noise,outlier,occlusion,rot}_{level}.npz`` holds the source ``x1`` (N, 2) and per
sample ``KKK`` the undisturbed target ``y2_KKK`` and the target a method is given, ``y2a_KKK``.  For def, noise,
outlier and rot, row i of ``y2`` is the image of ``x1[i]``.  In the occlusion files ``y2`` lacks the occluded part
and which source rows survive is not stored; the README says its rows keep the source's order, but in the stored
files they do not (from level 2 on ``x1`` is a permutation of the level-1 source and ``y2``'s rows follow neither
order), so :func:`occlusion_rows` recovers them from the geometry alone (``docs/notes/registration.md``).
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.interpolate import RBFInterpolator
from scipy.optimize import linear_sum_assignment

__all__ = ["KINDS", "LEVELS", "SHAPES", "ChuiSample", "chui_path", "load_chui", "occlusion_rows", "match_rows"]

SHAPES = ("fish", "chinese")
KINDS = ("def", "noise", "outlier", "occlusion", "rot")
LEVELS = {"def": (1, 2, 3, 4, 5), "noise": (1, 2, 3, 4, 5, 6), "outlier": (1, 2, 3, 4, 5),
          "occlusion": (1, 2, 3, 4, 5, 6), "rot": (1, 2, 3, 4, 5, 6)}

_TPS_SMOOTHING = (1e-3,)  # smoothing of match_rows' thin-plate fits (in turn; the last one scores)
_MATCH_ITERS = 20


@dataclass
class ChuiSample:
    """One sample of a CHUI file.

    Attributes
    ----------
    x : (N, 2) source ``x1``.
    y : (M, 2) the target a method is given, ``y2a``.
    truth : (n, 2) ground truth ``y2``: ``truth[j]`` is the image of ``x[rows[j]]``.
    rows : (n,) int, the source rows that have ground truth (all N rows except under occlusion).
    fit_residual : float
        Occlusion only: the mean residual of the thin-plate fit that scored ``rows`` (:func:`match_rows`); 0 otherwise.
    """

    x: np.ndarray
    y: np.ndarray
    truth: np.ndarray
    rows: np.ndarray
    fit_residual: float = 0.0


def chui_path(chui_dir: str | Path, shape: str, kind: str, level: int) -> Path:
    """The file of ``shape`` × ``kind`` × ``level``; raises ``ValueError`` for an unknown name or a missing file."""
    if shape not in SHAPES:
        raise ValueError(f"shape must be one of {SHAPES}, got {shape!r}")
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
    if level not in LEVELS[kind]:
        raise ValueError(f"level of {kind!r} must be one of {LEVELS[kind]}, got {level!r}")
    path = Path(chui_dir) / f"{shape}_{kind}_{level}.npz"
    if not path.is_file():
        raise ValueError(f"CHUI file {path} not found; pass --chui-dir the folder with the {{fish,chinese}}_KIND_LEVEL"
                         f".npz files (see the data folder's README.md)")
    return path


def load_chui(chui_dir: str | Path, shape: str, kind: str, level: int, samples: int | None = None,
              init=None) -> list[ChuiSample]:
    """The first ``samples`` samples (all if None) of one file, in sample order.

    ``init`` (occlusion only): a callable (x, y) -> list of (N, 2) guesses of the warped source, the starts of
    :func:`occlusion_rows`; None: :func:`_default_inits`.
    """
    path = chui_path(chui_dir, shape, kind, level)
    with np.load(path, allow_pickle=False) as d:
        x = np.asarray(d["x1"], dtype=float)
        ids = sorted(int(m.group(1)) for k in d.files if (m := re.fullmatch(r"y2a_(\d+)", k)))
        if samples is not None:
            ids = ids[:samples]
        out = []
        for i in ids:
            truth = np.asarray(d[f"y2_{i:03d}"], dtype=float)
            y = np.asarray(d[f"y2a_{i:03d}"], dtype=float)
            if kind == "occlusion":
                rows, res = occlusion_rows(x, truth, init)
                out.append(ChuiSample(x, y, truth, rows, res))
            else:
                if truth.shape != x.shape:
                    raise ValueError(f"{path}: y2_{i:03d} has shape {truth.shape}, expected {x.shape}")
                out.append(ChuiSample(x, y, truth, np.arange(len(x))))
    return out


def _default_inits(x: np.ndarray, y: np.ndarray) -> list[np.ndarray]:
    """Starts for :func:`occlusion_rows`: x moved onto y's centroid and spread, and SPR's T(x) with its defaults and
    with ``frame="own"``."""
    from leafsystems.registration.params import SprParams
    from leafsystems.registration.spr import register

    sx = np.sqrt(np.mean(np.sum((x - x.mean(0)) ** 2, axis=1)))
    sy = np.sqrt(np.mean(np.sum((y - y.mean(0)) ** 2, axis=1)))
    starts = [(x - x.mean(0)) * (sy / sx) + y.mean(0)]
    for p in (SprParams(), SprParams(frame="own")):
        starts.append(register(x, y, p).X_warped)
    return starts


def match_rows(x: np.ndarray, y: np.ndarray, start: np.ndarray) -> tuple[np.ndarray, float]:
    """The source rows whose images ``y`` (n, 2) are, by one-to-one assignment refined with a thin-plate fit.

    From a guess ``start`` (N, 2) of the warped source: assign each y_j a distinct source row by the Hungarian
    method on |y_j - z_i|², fit a smoothed thin-plate spline f with f(x[rows]) ≈ y, set z = f(x) and repeat until
    the rows stop changing (at most 20 times), for each smoothing of ``_TPS_SMOOTHING`` in turn (stiff to
    loose).  Returns (rows (n,) with ``y[j]`` the image of ``x[rows[j]]``, the
    fit's mean residual |f(x[rows_j]) - y_j|: about 1e-4 of the shape's size for a right assignment of CHUI's
    smooth warps, several times more with one pair of rows swapped).
    """
    z = np.asarray(start, dtype=float)
    rows = None
    res = np.inf
    for smoothing in _TPS_SMOOTHING:
        for it in range(_MATCH_ITERS):
            C = np.sum((y[:, None, :] - z[None, :, :]) ** 2, axis=2)
            _, new = linear_sum_assignment(C)
            if it > 0 and np.array_equal(new, rows):
                break
            rows = new
            f = RBFInterpolator(x[rows], y, kernel="thin_plate_spline", smoothing=smoothing)
            res = float(np.mean(np.linalg.norm(f(x[rows]) - y, axis=1)))
            z = f(x)
    return rows, res


def occlusion_rows(x: np.ndarray, truth: np.ndarray, init=None) -> tuple[np.ndarray, float]:
    """The source rows of an occluded target's ground truth ``truth`` (n, 2): :func:`match_rows` from every start
    of ``init(x, truth)`` (default :func:`_default_inits`), keeping the assignment of the smallest thin-plate
    residual.  Returns (rows (n,), that residual)."""
    starts = (init or _default_inits)(x, truth)
    best = None
    for s in starts:
        rows, res = match_rows(x, truth, s)
        if best is None or res < best[1]:
            best = (rows, res)
    return best
