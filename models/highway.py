"""The highway scenes of Sec. 7.3 (Figs. 7.8–7.10): two lanes, other cars at constant speeds in their lanes, and the
ego car's demonstrated trajectories (constant speed, quintic lane changes), in (x along the road, y across it, t)."""

from dataclasses import dataclass, field

import numpy as np

__all__ = ["LANE_WIDTH", "Car", "Demo", "HighwayConfig", "demos", "smoothstep", "demo_trajectory", "car_positions",
           "occupancy_points", "road_points", "random_test_cars"]


LANE_WIDTH = 3.5  # m; right lane centre y = 0, left lane centre y = LANE_WIDTH



@dataclass
class Car:
    """Another car: lane index (0 right, 1 left), position x at t = 0 (m, relative to the ego's start) and speed."""

    lane: int
    x0: float
    speed: float



@dataclass
class HighwayConfig:
    """The scene's and the transfer's sizes and samplings (SI units)."""

    car_length: float = 4.5  # m, every car
    car_width: float = 1.8
    horizon: float = 10.0  # s
    demo_dt: float = 0.1  # s, samples of the demonstration that are warped
    check_dt: float = 0.01  # s, dense collision / monotonicity check
    occupancy_dt: float = 0.5  # s, time spacing of the occupancy point sets
    outline_points: int = 8  # points on each footprint outline
    road_points: list[int] = field(default_factory=lambda: [9, 11])  # road-edge grid (x - v_0 t, t)
    scale: list[float] = field(default_factory=lambda: [10.0, 2.0, 1.0])  # L_x (m), L_y (m), L_t (s)
    speed_delta: float = 3.0  # m/s, test speeds uniform in ± this around the training speeds


@dataclass
class Demo:
    """A demonstration: ego speed v_0 (m/s) and lane changes as (start time, end time, target lane)."""

    speed: float
    changes: list[tuple[float, float, int]]
    cars: list[Car]



def demos() -> dict[str, Demo]:
    """The three training scenes with their demonstrations (hand-made, collision-free: checked at run time)."""
    return {
        "overtaking": Demo(22.0, [(0.5, 2.5, 1), (4.0, 6.0, 0)], [Car(0, 20.0, 15.0)]),
        "lane_switch": Demo(20.0, [(1.5, 3.5, 1)], [Car(0, 30.0, 15.0), Car(1, -20.0, 20.0), Car(1, 20.0, 20.0)]),
        "lane_switch_return": Demo(20.0, [(3.5, 5.5, 1), (7.5, 9.5, 0)],
                                   [Car(0, 50.0, 12.0), Car(1, -25.0, 28.0)]),
    }



def smoothstep(u: np.ndarray) -> np.ndarray:
    """Quintic 10u³ - 15u⁴ + 6u⁵ clamped to [0, 1] (zero slope and curvature at both ends)."""
    u = np.clip(u, 0.0, 1.0)
    return u**3 * (10 - 15 * u + 6 * u**2)



def demo_trajectory(demo: Demo, t: np.ndarray) -> np.ndarray:
    """(K, 3) samples (x, y, t) of the demonstration at times t (K,): constant speed, quintic lane changes."""
    y = np.zeros_like(t)
    lane = 0
    for t0, t1, target in demo.changes:
        y = y + (target - lane) * LANE_WIDTH * smoothstep((t - t0) / (t1 - t0))
        lane = target
    return np.column_stack([demo.speed * t, y, t])



def car_positions(cars: list[Car], t: np.ndarray) -> np.ndarray:
    """(K, C, 2) centre positions (x, y) of the cars at times t (K,)."""
    x = np.array([c.x0 for c in cars])[None] + np.outer(t, [c.speed for c in cars])
    y = np.broadcast_to(np.array([c.lane * LANE_WIDTH for c in cars], float), x.shape)
    return np.stack([x, y], axis=-1)



def occupancy_points(cars: list[Car], cfg: HighwayConfig) -> np.ndarray:
    """(N, 3) points (x, y, t) on the cars' footprint outlines at every ``occupancy_dt`` over the horizon."""
    t = np.arange(0.0, cfg.horizon + 1e-9, cfg.occupancy_dt)
    u = np.linspace(0.0, 1.0, cfg.outline_points, endpoint=False)
    L, W = cfg.car_length, cfg.car_width
    per = 2 * (L + W)
    d = u * per  # walk around the rectangle
    outline = np.where(
        (d < L)[:, None], np.column_stack([-L / 2 + d, np.full_like(d, -W / 2)]),
        np.where((d < L + W)[:, None], np.column_stack([np.full_like(d, L / 2), -W / 2 + d - L]),
                 np.where((d < 2 * L + W)[:, None], np.column_stack([L / 2 - (d - L - W), np.full_like(d, W / 2)]),
                          np.column_stack([np.full_like(d, -L / 2), W / 2 - (d - 2 * L - W)]))))
    centres = car_positions(cars, t)  # (K, C, 2)
    pts = centres[:, :, None, :] + outline[None, None]  # (K, C, P, 2)
    tt = np.broadcast_to(t[:, None, None, None], pts.shape[:3] + (1,))
    return np.concatenate([pts, tt], axis=-1).reshape(-1, 3)



def road_points(demo: Demo, cfg: HighwayConfig, x_range: tuple[float, float]) -> np.ndarray:
    """(N, 3) points (x, y, t) on both road edges over a grid of (x - v_0 t, t)."""
    nx, nt = cfg.road_points
    xr, t = np.meshgrid(np.linspace(*x_range, nx), np.linspace(0.0, cfg.horizon, nt))
    pts = []
    for y in (-LANE_WIDTH / 2, 1.5 * LANE_WIDTH):
        pts.append(np.column_stack([xr.ravel() + demo.speed * t.ravel(), np.full(xr.size, y), t.ravel()]))
    return np.concatenate(pts)



def random_test_cars(demo: Demo, rng: np.random.Generator, delta: float) -> list[Car]:
    """The training cars with speeds drawn uniformly in ± ``delta`` (m/s)."""
    return [Car(c.lane, c.x0, c.speed + rng.uniform(-delta, delta)) for c in demo.cars]
