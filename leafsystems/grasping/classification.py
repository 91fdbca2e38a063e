"""Object classification by registration (dissertation Sec. 5.3, "Dissimilarity Measure", Eqs. 5.6-5.8).

Every source object X_k of the grasp database is registered onto the segmented target cloud Y (after the common
rigid pre-alignment, :func:`leafsystems.grasping.alignment.prealign`), and the class is

    k* = argmin_k D(T_k(X_k), Y) + κ δ_k                                               (5.8, extended)

with D the symmetric mean nearest-neighbour distance of (5.6)-(5.7), measured with the source's 5 mm cloud
(``FamilyEntry.cloud_full``) warped by T_k, and δ_k the map's mean distortion: the mean over the source points of
the absolute log singular values of ∇T_k (0 for a rigid map; a size change s adds |log s|).  (5.8) as printed
(κ = 0) lets a smooth field flatten a 3-D source onto a flat target with a small residual, so a toy manipulator
"explains" a pair of pliers; a same-family map is nearly isometric (``docs/derivations/grasping.md``, section 2).
If the least score exceeds its family's threshold (``FamilyEntry.threshold``, calibrated when the database is made;
``unknown_threshold`` where a family has none) the object is of no known family (``Classification.family`` None).

Methods: ``"spr"`` (the skill: SPR with the Sec. 5.4 parameters β = 2, λ = 50, μ = 0.1, K = 5, tolerance 1e-4),
``"cpd"`` (pycpd's non-rigid CPD with the same β, λ, μ) and ``"icp"`` (rigid ICP: template matching).
"""
import time
from dataclasses import dataclass, field

import numpy as np

from leafsystems.grasping.alignment import ComposedMap, dissimilarity, prealign
from leafsystems.grasping.baselines import cpd_map, icp_map
from leafsystems.grasping.database import FamilyEntry, GraspDatabase
from leafsystems.registration.params import SprParams
from leafsystems.registration.spr import register

__all__ = ["METHODS", "grasp_spr_params", "ClassifierConfig", "Match", "Classification", "register_source",
           "classify", "distortion"]

METHODS = ("spr", "cpd", "icp")


def grasp_spr_params() -> SprParams:
    """SPR for grasp transfer: Sec. 5.4's β = 2, λ = 50, μ = 0.1, K = 5 and tolerance 1e-4, in the source's frame
    (the sets are pre-aligned), at most 50 EM iterations, without the visibility prior's second pass (γ = 0: it
    doubled the time and did not improve the transfer, ``docs/notes/grasping.md``), the relative-Q̃ test of Sec. 5.4's
    tolerance (``converge="q"``, pinned when the default test changed), μ fixed (``estimate_w=False``:
    an estimated μ would explain a wrong family's unmatched parts as outliers and hide the dissimilarity)."""
    return SprParams(beta=2.0, lam=50.0, w=0.1, k=5, tol=1e-4, converge="q", max_iter=50, robust_normalize=False,
                     gamma=0.0, estimate_w=False)


@dataclass
class ClassifierConfig:
    """``method`` (one of :data:`METHODS`); ``unknown_threshold`` (m): a cap on the least score D + κ δ over
    the families' own thresholds (``family_thresholds``; both off, inf and False: argmin only, as the baselines);
    ``distortion_weight`` κ (m); the pre-alignment's ``yaws``,
    ``prealign_points`` and ``prealign_iterations``; ``hypotheses``: the registration runs from that many of
    the best distinct pre-alignments and keeps the one of least D (articulated objects can fit rigidly in several
    headings); ``spr`` the SPR parameters; ``cpd_max_iter`` CPD's iteration
    cap (its tolerance and β, λ, μ are SPR's)."""

    method: str = "spr"
    unknown_threshold: float = 0.02
    family_thresholds: bool = True
    distortion_weight: float = 0.005
    yaws: int = 12
    prealign_points: int = 300
    prealign_iterations: int = 12
    hypotheses: int = 2
    spr: SprParams = field(default_factory=grasp_spr_params)
    cpd_max_iter: int = 30

    def validate(self) -> None:
        if self.method not in METHODS:
            raise ValueError(f"ClassifierConfig.method must be one of {METHODS}, got {self.method!r}")
        if not (np.isfinite(self.distortion_weight) and self.distortion_weight >= 0):
            raise ValueError(f"ClassifierConfig.distortion_weight must be >= 0 (m), got {self.distortion_weight!r}")
        if not self.unknown_threshold > 0:  # inf: no threshold (the baselines)
            raise ValueError(f"ClassifierConfig.unknown_threshold must be > 0 (m, inf: none), got "
                             f"{self.unknown_threshold!r}")
        if int(self.yaws) < 1:
            raise ValueError(f"ClassifierConfig.yaws must be >= 1, got {self.yaws!r}")
        self.spr.validate()


@dataclass
class Match:
    """One source registered onto the target: D of (5.7) (m), the distortion δ of the map, the score D + κ δ (m;
    inf when every registration failed, e.g. went non-finite), the map T (source frame → world; None then), the registration's own wall-clock and process CPU times (s; SPR, CPD or ICP,
    summed over the hypotheses, without the pre-alignment: on one BLAS thread the CPU time is what an idle core
    takes, the wall time also counts other processes on a shared machine), the number of registrations run and
    the pre-alignment's time (s)."""

    family: str
    D: float
    distortion: float
    score: float
    mapping: object
    register_s: float
    registrations: int
    prealign_s: float
    register_cpu_s: float = 0.0


@dataclass
class Classification:
    """The outcome of (5.8): ``family`` (None: unknown), its ``index`` in the database (-1: unknown), the scores
    D + κ δ (K,) per database family (m), and every family's :class:`Match`."""

    family: str | None
    index: int
    scores: np.ndarray
    matches: dict


def register_source(entry: FamilyEntry, Y: np.ndarray, cfg: ClassifierConfig, tz: float = 0.0,
                    family: str = "") -> Match:
    """Registers the source ``entry`` onto the target cloud Y (M, 3) (world, m) with ``cfg.method``; ``tz`` is the
    table height (the source's table plane is z = 0)."""
    t0 = time.perf_counter()
    candidates = prealign(entry.cloud, Y, cfg.yaws, cfg.prealign_points, cfg.prealign_iterations, tz=tz)
    t1 = time.perf_counter()
    best, reg_s, cpu_s = None, 0.0, 0.0
    for pre, _ in candidates[:max(int(cfg.hypotheses), 1)]:
        t2, c2 = time.perf_counter(), time.process_time()
        X = entry.cloud @ pre[:3, :3].T + pre[:3, 3]
        try:
            with np.errstate(over="ignore", invalid="ignore"):
                if cfg.method == "spr":
                    mapping = ComposedMap(pre, register(X, Y, cfg.spr))
                elif cfg.method == "cpd":
                    mapping = ComposedMap(pre, cpd_map(X, Y, cfg.spr.beta, cfg.spr.lam, cfg.spr.w,
                                                       int(cfg.cpd_max_iter), cfg.spr.tol))
                else:
                    mapping = icp_map(entry.cloud, Y, pre)
                warped = mapping.transform(entry.cloud_full)
            ok = bool(np.all(np.isfinite(warped)))
        except (ValueError, np.linalg.LinAlgError):  # a registration that lost every correspondence
            ok = False
        reg_s += time.perf_counter() - t2
        cpu_s += time.process_time() - c2
        if not ok:  # a failed hypothesis (non-finite map): no score
            continue
        D = dissimilarity(warped, Y)
        delta = distortion(mapping, entry.cloud)
        score = D + cfg.distortion_weight * delta
        if best is None or score < best.score:
            best = Match(family, D, delta, score, mapping, 0.0, 0, 0.0)
    if best is None:  # every hypothesis failed: this source cannot explain Y
        best = Match(family, float("inf"), float("nan"), float("inf"), None, 0.0, 0, 0.0)
    best.register_s, best.register_cpu_s, best.prealign_s = reg_s, cpu_s, t1 - t0
    best.registrations = min(len(candidates), max(int(cfg.hypotheses), 1))
    return best


def distortion(mapping, X: np.ndarray) -> float:
    """δ: the mean over the points of X (N, 3) of the mean absolute log singular value of ∇T (dimensionless)."""
    sv = np.linalg.svd(mapping.jacobian(X), compute_uv=False)
    return float(np.mean(np.abs(np.log(np.maximum(sv, 1e-9)))))


def classify(Y: np.ndarray, db: GraspDatabase, cfg: ClassifierConfig | None = None, tz: float = 0.0
             ) -> Classification:
    """k* of (5.8) for the target cloud Y (M, 3) (world, m) over the families of ``db``."""
    cfg = ClassifierConfig() if cfg is None else cfg
    cfg.validate()
    Y = np.asarray(Y, float)
    if Y.ndim != 2 or Y.shape[1] != 3 or len(Y) < cfg.spr.k + 1:
        raise ValueError(f"Y must be a (M, 3) cloud with M > {cfg.spr.k}, got shape {Y.shape}")
    matches = {f: register_source(db[f], Y, cfg, tz, f) for f in db.families}
    S = np.array([matches[f].score for f in db.families])
    k = int(np.argmin(S))
    limit = db[db.families[k]].threshold if cfg.family_thresholds else float("nan")
    limit = cfg.unknown_threshold if not np.isfinite(limit) else min(limit, cfg.unknown_threshold)
    if S[k] > limit:
        return Classification(None, -1, S, matches)
    return Classification(db.families[k], k, S, matches)


