"""Re-planning in configuration-time space (Sec. 7.3): a trajectory (x, y, t) warped by SPR between highway scenes
registered in the frame moving with the ego's demonstrated speed, and the checks of a warped trajectory (time
monotonicity, a dense separating-axis collision check, on the road).

The registration frame: ξ = ((x − v_0 t)/L_x, y/L_y, t/L_t); a scene's point set is the other cars' occupancy, the
road edges and the ego's footprint at t = 0.
"""

from dataclasses import dataclass

import numpy as np

from leafsystems.registration.params import SprParams
from leafsystems.registration.spr import register
from models.highway import (LANE_WIDTH, Car, Demo, HighwayConfig, car_positions, demo_trajectory, occupancy_points,
                            road_points, smoothstep)

__all__ = ["to_registration_frame", "from_registration_frame", "rect_corners", "rectangles_overlap", "CheckResult",
           "check_trajectory", "scene_points", "transfer", "pin_ends", "end_errors"]


def to_registration_frame(P: np.ndarray, v0: float, scale) -> np.ndarray:
    """(x, y, t) → ξ = ((x - v_0 t)/L_x, y/L_y, t/L_t)."""
    P = np.asarray(P, float)
    return np.column_stack([(P[:, 0] - v0 * P[:, 2]) / scale[0], P[:, 1] / scale[1], P[:, 2] / scale[2]])



def from_registration_frame(Xi: np.ndarray, v0: float, scale) -> np.ndarray:
    """The inverse of :func:`to_registration_frame`."""
    t = Xi[:, 2] * scale[2]
    return np.column_stack([Xi[:, 0] * scale[0] + v0 * t, Xi[:, 1] * scale[1], t])



def rect_corners(c: np.ndarray, heading: np.ndarray, L: float, W: float) -> np.ndarray:
    """(K, 4, 2) corners of rectangles with centres c (K, 2) and headings (K,)."""
    u = np.stack([np.cos(heading), np.sin(heading)], -1)
    n = np.stack([-u[:, 1], u[:, 0]], -1)
    s = np.array([[1, 1], [1, -1], [-1, -1], [-1, 1]]) * [L / 2, W / 2]
    return c[:, None] + s[None, :, :1] * u[:, None] + s[None, :, 1:] * n[:, None]



def rectangles_overlap(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Separating-axis test of convex quadrilaterals A, B (K, 4, 2): (K,) True where they overlap."""
    overlap = np.ones(len(A), bool)
    for P in (A, B):
        for i in range(2):  # two edge normals per rectangle
            e = P[:, i + 1] - P[:, i]
            axis = np.stack([-e[:, 1], e[:, 0]], -1)
            pa = np.einsum("kpd,kd->kp", A, axis)
            pb = np.einsum("kpd,kd->kp", B, axis)
            overlap &= (pa.max(1) > pb.min(1)) & (pb.max(1) > pa.min(1))
    return overlap



@dataclass
class CheckResult:
    time_monotone: bool
    collision_free: bool
    min_dt: float  # smallest warped time step (s)
    collisions: int  # check instants with an overlap (or off the road)



def check_trajectory(P: np.ndarray, cars: list[Car], cfg: HighwayConfig) -> CheckResult:
    """Time monotonicity and a dense collision check of a trajectory P (K, 3) of (x, y, t) samples (see module)."""
    P = np.asarray(P, float)
    if P.ndim != 2 or P.shape[1] != 3 or len(P) < 2 or not np.all(np.isfinite(P)):
        raise ValueError(f"P must be a finite (K >= 2, 3) array of (x, y, t), got shape {P.shape}")
    dt = np.diff(P[:, 2])
    if not np.all(dt > 0):
        return CheckResult(False, False, float(dt.min()), -1)
    t = np.arange(P[0, 2], P[-1, 2], cfg.check_dt)
    xy = np.column_stack([np.interp(t, P[:, 2], P[:, 0]), np.interp(t, P[:, 2], P[:, 1])])
    v = np.gradient(xy, t, axis=0)
    ego = rect_corners(xy, np.arctan2(v[:, 1], v[:, 0]), cfg.car_length, cfg.car_width)
    hit = np.zeros(len(t), bool)
    others = car_positions(cars, t)
    for c in range(len(cars)):
        hit |= rectangles_overlap(ego, rect_corners(others[:, c], np.zeros(len(t)), cfg.car_length,
                                                     cfg.car_width))
    hit |= (ego[..., 1].min(1) < -LANE_WIDTH / 2) | (ego[..., 1].max(1) > 1.5 * LANE_WIDTH)  # off the road
    return CheckResult(True, not hit.any(), float(dt.min()), int(hit.sum()))



def scene_points(demo: Demo, cars: list[Car], cfg: HighwayConfig) -> np.ndarray:
    """The registered point set of a scene in the scaled moving frame ξ: the other cars' occupancy, the road edges
    and the ego's own footprint at t = 0 (its initial state is part of the scene and the same in every test)."""
    occ = to_registration_frame(occupancy_points(cars, cfg), demo.speed, cfg.scale)
    lo, hi = occ[:, 0].min() * cfg.scale[0], occ[:, 0].max() * cfg.scale[0]
    road = to_registration_frame(road_points(demo, cfg, (lo, hi)), demo.speed, cfg.scale)
    ego = occupancy_points([Car(0, 0.0, demo.speed)], cfg)
    ego = to_registration_frame(ego[ego[:, 2] == 0.0], demo.speed, cfg.scale)
    return np.concatenate([occ, road, ego])



def transfer(demo: Demo, test_cars: list[Car], cfg: HighwayConfig, t: np.ndarray, params: SprParams):
    """Warps the demonstration sampled at t into the scene with ``test_cars``: (P' (K, 3) in (x, y, t), SprResult)."""
    X = scene_points(demo, demo.cars, cfg)
    Y = scene_points(demo, test_cars, cfg)
    res = register(X, Y, params)
    xi = to_registration_frame(demo_trajectory(demo, t), demo.speed, cfg.scale)
    return from_registration_frame(res.transform(xi), demo.speed, cfg.scale), res



def end_errors(P: np.ndarray, demo: Demo) -> tuple[float, float]:
    """(start error, goal error) of a trajectory P (K, 3) of (x, y, t) samples, m: the start's distance in (x, y)
    from where the ego is at t = 0, (0, 0), with its time (s, as m: a start in the past or future is off too), and
    the end's lateral distance from the demonstration's final lane centre (the goal is a lane, not a place)."""
    goal_y = demo_trajectory(demo, np.array([np.inf]))[0, 1]
    return float(np.linalg.norm(P[0])), float(abs(P[-1, 1] - goal_y))


def pin_ends(P: np.ndarray, t_demo: np.ndarray, demo: Demo, blend_time: float) -> np.ndarray:
    """The warped trajectory P (K, 3) (samples of the demonstration at times ``t_demo`` (K,) mapped by T) moved to
    start where the ego is and end in its goal lane: the start offset (0, 0, 0) − P(0) is added with weight
    1 − s(t/b) and the goal's lateral offset with weight s((t − t_end + b)/b) (s the quintic smoothstep, b =
    ``blend_time`` s along the demonstration), so the middle of the warp is untouched."""
    P = np.asarray(P, float)
    t = np.asarray(t_demo, float)
    if P.shape != (len(t), 3):
        raise ValueError(f"P must be a ({len(t)}, 3) array matching t_demo, got {P.shape}")
    if not (np.isfinite(blend_time) and blend_time > 0):
        raise ValueError(f"blend_time must be a finite number > 0 (s), got {blend_time!r}")
    w0 = 1.0 - smoothstep(t / blend_time)
    out = P + w0[:, None] * (-P[0])
    goal_y = demo_trajectory(demo, np.array([np.inf]))[0, 1]
    w1 = smoothstep((t - t[-1] + blend_time) / blend_time)
    out[:, 1] += w1 * (goal_y - out[-1, 1])
    return out
