"""The planar rope cases of Sec. 7.4 (Figs. 7.11, 7.12, 7.15, 7.16): training manipulations (frames of an inextensible
rope, one end fixed at the origin) and randomised test ropes.

Cases: ``L_to_vertical`` (an L with equal legs straightened upward; the test L has unequal legs and another length),
``L_to_horizontal`` (the same L laid out horizontally), ``bend_90`` (a straight rope bent 90° around a shaft; the test
rope starts curved).  Curves are (N+1, 2) vertex arrays in m; frames (T, N+1, 2).
"""

from dataclasses import dataclass, field

import numpy as np

from leafsystems.replanning.tangent_space import integrate_tangents

__all__ = ["CASES", "RopeCaseConfig", "training_frames", "initial_test_rope"]


@dataclass
class RopeCaseConfig:
    segments: int = 20  # the dissertation's rope: 20 links of 2 cm
    train_length: float = 0.4  # m
    frames: int = 4  # t = 1 … 4 as in Fig. 7.13
    test_length_range: list[float] = field(default_factory=lambda: [0.3, 0.5])  # m, uniform
    leg_fraction_range: list[float] = field(default_factory=lambda: [0.2, 0.4])  # first leg of the test L
    curvature_range: list[float] = field(default_factory=lambda: [-3.0, 3.0])  # 1/m, initial arc of the bend test
    shaft_radius: float = 0.03  # m, bend_90
    angle_scale: float = 1.0 / np.pi  # weight of θ in T-SPR's tangent graph


CASES = ("L_to_vertical", "L_to_horizontal", "bend_90")



def _blend(theta0: np.ndarray, theta1: np.ndarray, frames: int) -> np.ndarray:
    """(frames, N) angles moving linearly from theta0 to theta1 (an inextensible motion once integrated)."""
    a = np.linspace(0.0, 1.0, frames)[:, None]
    return (1 - a) * theta0 + a * theta1



def _l_angles(n: int, first_leg: float) -> np.ndarray:
    k = int(round(first_leg * n))
    return np.r_[np.zeros(k), np.full(n - k, np.pi / 2)]



def _bend_angles(s: np.ndarray, length: float, radius: float) -> np.ndarray:
    """Straight, then a quarter circle of the given radius centred on the rope, then straight: 0 → π/2."""
    arc = np.pi / 2 * radius
    s0 = length / 2 - arc / 2
    return np.clip((s - s0) / radius, 0.0, np.pi / 2)



def training_frames(case: str, cfg: RopeCaseConfig) -> np.ndarray:
    """(T, N+1, 2) training frames of a case, fixed end at the origin."""
    n, L = cfg.segments, cfg.train_length
    d = np.full(n, L / n)
    s = np.cumsum(d) - d / 2
    if case == "L_to_vertical":
        th = _blend(_l_angles(n, 0.5), np.full(n, np.pi / 2), cfg.frames)
    elif case == "L_to_horizontal":
        th = _blend(_l_angles(n, 0.5), np.zeros(n), cfg.frames)
    elif case == "bend_90":
        th = _blend(np.zeros(n), _bend_angles(s, L, cfg.shaft_radius), cfg.frames)
    else:
        raise ValueError(f"case must be one of {CASES}, got {case!r}")
    return integrate_tangents(np.zeros(2), th, d)



def initial_test_rope(case: str, cfg: RopeCaseConfig, rng: np.random.Generator | None) -> np.ndarray:
    """(N+1, 2) a test rope's initial shape; ``rng=None`` gives the nominal test (the first trial)."""
    n = cfg.segments
    lo, hi = cfg.test_length_range
    L = (lo + hi) / 2 if rng is None else rng.uniform(lo, hi)
    d = np.full(n, L / n)
    if case in ("L_to_vertical", "L_to_horizontal"):
        f = cfg.leg_fraction_range[0] if rng is None else rng.uniform(*cfg.leg_fraction_range)
        th = _l_angles(n, f)
    else:
        kappa = cfg.curvature_range[1] if rng is None else rng.uniform(*cfg.curvature_range)
        th = kappa * (np.cumsum(d) - d / 2)
    return integrate_tangents(np.zeros(2), th, d)
