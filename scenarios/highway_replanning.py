"""Trajectory re-planning in configuration-time space (dissertation Sec. 7.3, Figs. 7.7-7.10): a car on a highway.

The ego car (2 DOF: x along the road, y across it) follows a demonstrated trajectory among other cars that drive at
constant speeds in their lanes.  Configuration-time space is (x, y, t); it is registered in the frame moving with
the ego's demonstrated speed v_0 and scaled per axis::

    ξ = ((x - v_0 t) / L_x,  y / L_y,  t / L_t)

(the other cars' occupancy is then a set of slanted tubes whose slope is their speed relative to v_0).  Point sets:
each other car's footprint outline at ``occupancy_dt`` intervals (its occupancy in (x, y, t)), plus the two road
edges sampled over the same (x - v_0 t, t) window, which pins the lanes.  A test scene changes the other cars'
speeds; SPR (:func:`leafsystems.spr.register`, the full non-rigid field) maps the training occupancy onto the test
occupancy, and the demonstrated trajectory's samples (x, y, t) are mapped through the same T (Sec. 7.3: the
trajectory is transformed "as before", (7.1)).

Checks of each warped trajectory:

* ``time_monotone``: t' strictly increases along the densely sampled (``check_dt``) demonstration — a warp that
  goes back in time is not a trajectory (it is reported, never used);
* ``collision_free``: the ego's footprint (a rectangle turned to the heading of its velocity) does not overlap any
  other car's footprint at any time of a 10 ms grid over the warped trajectory's time span (separating-axis test),
  and the trajectory stays on the road;
* ``start_error_m``: how far T moved the ego's start (x, y) at t = 0 (the ego's initial footprint is registered
  in both scenes as an anchor; the warped trajectory starts where T puts it, which is reported, not corrected).

Cases (Figs. 7.8-7.10): ``overtaking`` (pass a slower car in the ego lane and return), ``lane_switch`` (leave the
lane of a slow car into the gap between two cars in the left lane), ``lane_switch_return`` (wait for a faster car
in the left lane to pass, switch behind it, pass a slow car, return).  ``summary``: per case the
``collision_free`` and ``time_monotone`` rates over randomised speeds, and ``unwarped_collision_free`` (the
demonstration replayed unchanged in the test scene) for comparison.  Writes ``results.json`` and ``CASE.png``.

Measured (``python -m scenarios.highway_replanning``, 50 speed draws per case, ±3 m/s, seed 0): every warped
trajectory is time-monotone; collision-free overtaking 100 % (unwarped demonstration 86 %), lane switch 84 % (56 %),
lane switch and return 100 % (48 %).  The lane-switch failures are draws where the left-lane gap closes (rear car
≥ 20.6 m/s, front car ≤ 18.7 m/s): the warped ego keeps its speed profile and is caught in the closing gap.  T moves
the ego's start by a median 1.7-1.9 m (reported per trial as ``start_error_m``).
"""

from dataclasses import dataclass, field

import numpy as np

from leafsystems.spr import SprParams, register
from scenarios._common import ScenarioContext, map_trials, save_figure, scenario_main

DESCRIPTION = "Highway trajectory re-planning in configuration-time space by SPR (Sec. 7.3, Figs. 7.8-7.10)."

CASES = ("overtaking", "lane_switch", "lane_switch_return")
LANE_WIDTH = 3.5  # m; right lane centre y = 0, left lane centre y = LANE_WIDTH


@dataclass
class Car:
    """Another car: lane index (0 right, 1 left), position x at t = 0 (m, relative to the ego's start) and speed."""

    lane: int
    x0: float
    speed: float


@dataclass
class Demo:
    """A demonstration: ego speed v_0 (m/s) and lane changes as (start time, end time, target lane)."""

    speed: float
    changes: list[tuple[float, float, int]]
    cars: list[Car]


@dataclass
class HighwayReplanningConfig:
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
    spr: SprParams = field(default_factory=SprParams)
    trials: int = 50
    quick_trials: int = 5


def demos() -> dict[str, Demo]:
    """The three training scenes with their demonstrations (hand-made, collision-free: checked at run time)."""
    return {
        "overtaking": Demo(22.0, [(0.5, 2.5, 1), (4.0, 6.0, 0)], [Car(0, 20.0, 15.0)]),
        "lane_switch": Demo(20.0, [(1.5, 3.5, 1)], [Car(0, 30.0, 15.0), Car(1, -20.0, 20.0), Car(1, 20.0, 20.0)]),
        "lane_switch_return": Demo(20.0, [(3.5, 5.5, 1), (7.5, 9.5, 0)],
                                   [Car(0, 50.0, 12.0), Car(1, -25.0, 28.0)]),
    }


# ------------------------------------------------------------------------------------------------------------------
# Kinematics, occupancy and the collision check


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


def occupancy_points(cars: list[Car], cfg: HighwayReplanningConfig) -> np.ndarray:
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


def road_points(demo: Demo, cfg: HighwayReplanningConfig, x_range: tuple[float, float]) -> np.ndarray:
    """(N, 3) points (x, y, t) on both road edges over a grid of (x - v_0 t, t)."""
    nx, nt = cfg.road_points
    xr, t = np.meshgrid(np.linspace(*x_range, nx), np.linspace(0.0, cfg.horizon, nt))
    pts = []
    for y in (-LANE_WIDTH / 2, 1.5 * LANE_WIDTH):
        pts.append(np.column_stack([xr.ravel() + demo.speed * t.ravel(), np.full(xr.size, y), t.ravel()]))
    return np.concatenate(pts)


def to_registration_frame(P: np.ndarray, v0: float, scale) -> np.ndarray:
    """(x, y, t) → ξ = ((x - v_0 t)/L_x, y/L_y, t/L_t)."""
    P = np.asarray(P, float)
    return np.column_stack([(P[:, 0] - v0 * P[:, 2]) / scale[0], P[:, 1] / scale[1], P[:, 2] / scale[2]])


def from_registration_frame(Xi: np.ndarray, v0: float, scale) -> np.ndarray:
    """The inverse of :func:`to_registration_frame`."""
    t = Xi[:, 2] * scale[2]
    return np.column_stack([Xi[:, 0] * scale[0] + v0 * t, Xi[:, 1] * scale[1], t])


def _rect_corners(c: np.ndarray, heading: np.ndarray, L: float, W: float) -> np.ndarray:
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


def check_trajectory(P: np.ndarray, cars: list[Car], cfg: HighwayReplanningConfig) -> CheckResult:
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
    ego = _rect_corners(xy, np.arctan2(v[:, 1], v[:, 0]), cfg.car_length, cfg.car_width)
    hit = np.zeros(len(t), bool)
    others = car_positions(cars, t)
    for c in range(len(cars)):
        hit |= rectangles_overlap(ego, _rect_corners(others[:, c], np.zeros(len(t)), cfg.car_length,
                                                     cfg.car_width))
    hit |= (ego[..., 1].min(1) < -LANE_WIDTH / 2) | (ego[..., 1].max(1) > 1.5 * LANE_WIDTH)  # off the road
    return CheckResult(True, not hit.any(), float(dt.min()), int(hit.sum()))


# ------------------------------------------------------------------------------------------------------------------
# Transfer


def scene_points(demo: Demo, cars: list[Car], cfg: HighwayReplanningConfig) -> np.ndarray:
    """The registered point set of a scene in the scaled moving frame ξ: the other cars' occupancy, the road edges
    and the ego's own footprint at t = 0 (its initial state is part of the scene and the same in every test)."""
    occ = to_registration_frame(occupancy_points(cars, cfg), demo.speed, cfg.scale)
    lo, hi = occ[:, 0].min() * cfg.scale[0], occ[:, 0].max() * cfg.scale[0]
    road = to_registration_frame(road_points(demo, cfg, (lo, hi)), demo.speed, cfg.scale)
    ego = occupancy_points([Car(0, 0.0, demo.speed)], cfg)
    ego = to_registration_frame(ego[ego[:, 2] == 0.0], demo.speed, cfg.scale)
    return np.concatenate([occ, road, ego])


def transfer(demo: Demo, test_cars: list[Car], cfg: HighwayReplanningConfig, t: np.ndarray):
    """Warps the demonstration sampled at t into the scene with ``test_cars``: (P' (K, 3) in (x, y, t), SprResult)."""
    X = scene_points(demo, demo.cars, cfg)
    Y = scene_points(demo, test_cars, cfg)
    res = register(X, Y, cfg.spr)
    xi = to_registration_frame(demo_trajectory(demo, t), demo.speed, cfg.scale)
    return from_registration_frame(res.transform(xi), demo.speed, cfg.scale), res


def random_test_cars(demo: Demo, rng: np.random.Generator, delta: float) -> list[Car]:
    """The training cars with speeds drawn uniformly in ± ``delta`` (m/s)."""
    return [Car(c.lane, c.x0, c.speed + rng.uniform(-delta, delta)) for c in demo.cars]


def run_trial(item) -> dict:
    """One randomised test scene of one case (module-level for the process pool)."""
    cfg, case, seed = item
    demo = demos()[case]
    cars = random_test_cars(demo, np.random.default_rng(seed), cfg.speed_delta)
    t_dense = np.arange(0.0, cfg.horizon + 1e-9, cfg.check_dt)
    P, res = transfer(demo, cars, cfg, t_dense)
    warped = check_trajectory(P, cars, cfg)
    plain = check_trajectory(demo_trajectory(demo, t_dense), cars, cfg)
    return {"case": case, "seed": seed, "speeds": [c.speed for c in cars], "time_monotone": warped.time_monotone,
            "collision_free": warped.collision_free, "collisions": warped.collisions, "min_dt_s": warped.min_dt,
            "unwarped_collision_free": plain.collision_free, "spr_iterations": res.iterations,
            "start_error_m": float(np.linalg.norm(P[0, :2] - [0.0, 0.0])), "start_time_s": float(P[0, 2])}


# ------------------------------------------------------------------------------------------------------------------
# Plots and the scenario


def plot_case(ctx: ScenarioContext, case: str, cfg: HighwayReplanningConfig, cars: list[Car]) -> None:
    """CASE.png: training and test scenes in configuration-time space (ξ frame), and the test scene's x-y plane."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    demo = demos()[case]
    t = np.arange(0.0, cfg.horizon + 1e-9, cfg.demo_dt)
    P_demo = demo_trajectory(demo, t)
    P_warp, _ = transfer(demo, cars, cfg, t)
    fig = plt.figure(figsize=(16, 5))
    for i, (title, scene_cars, paths) in enumerate((
            ("training", demo.cars, [(P_demo, "tab:red", "demonstration")]),
            ("test", cars, [(P_warp, "tab:green", "warped"), (P_demo, "tab:red", "demonstration (unwarped)")]))):
        ax = fig.add_subplot(1, 3, i + 1, projection="3d")
        occ = occupancy_points(scene_cars, cfg)
        o = to_registration_frame(occ, demo.speed, [1.0, 1.0, 1.0])
        ax.scatter(o[:, 0], o[:, 1], o[:, 2], s=1, c="tab:gray", alpha=0.4)
        for P, color, label in paths:
            q = to_registration_frame(P, demo.speed, [1.0, 1.0, 1.0])
            ax.plot(q[:, 0], q[:, 1], q[:, 2], color=color, lw=2, label=label,
                    ls="--" if "unwarped" in label else "-")
        ax.set_xlabel("x - v0 t (m)")
        ax.set_ylabel("y (m)")
        ax.set_zlabel("t (s)")
        speeds = ", ".join(f"{c.speed:.1f}" for c in scene_cars)
        ax.set_title(f"{case}: {title} (cars {speeds} m/s, ego {demo.speed:.0f})", fontsize=9)
        ax.legend(fontsize=7)
    ax = fig.add_subplot(1, 3, 3)
    check = check_trajectory(P_warp, cars, cfg)
    snaps = np.linspace(0.0, P_warp[-1, 2] if check.time_monotone else cfg.horizon, 6)
    for k, ts in enumerate(snaps):
        a = 0.25 + 0.75 * k / (len(snaps) - 1)
        for c in car_positions(cars, np.array([ts]))[0]:
            ax.add_patch(plt.Rectangle(c - [cfg.car_length / 2, cfg.car_width / 2], cfg.car_length, cfg.car_width,
                                       color="tab:gray", alpha=a))
        if check.time_monotone:
            e = [np.interp(ts, P_warp[:, 2], P_warp[:, 0]), np.interp(ts, P_warp[:, 2], P_warp[:, 1])]
            ax.add_patch(plt.Rectangle(np.array(e) - [cfg.car_length / 2, cfg.car_width / 2], cfg.car_length,
                                       cfg.car_width, color="tab:green", alpha=a))
    ax.plot(P_warp[:, 0], P_warp[:, 1], color="tab:green")
    for y in (-LANE_WIDTH / 2, LANE_WIDTH / 2, 1.5 * LANE_WIDTH):
        ax.axhline(y, color="k", lw=0.8, ls="-" if y != LANE_WIDTH / 2 else "--")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"test scene, snapshots every {snaps[1]:.1f} s "
                 f"({'collision-free' if check.collision_free else 'COLLISION'})", fontsize=9)
    ax.set_ylim(-LANE_WIDTH, 2.5 * LANE_WIDTH)
    save_figure(fig, ctx, f"{case}.png")


def run(cfg: HighwayReplanningConfig, ctx: ScenarioContext) -> dict:
    t_dense = np.arange(0.0, cfg.horizon + 1e-9, cfg.check_dt)
    training = {}
    for case, demo in demos().items():
        c = check_trajectory(demo_trajectory(demo, t_dense), demo.cars, cfg)
        if not c.collision_free:
            raise RuntimeError(f"{case}: the demonstration collides in its own training scene")
        training[case] = c.collision_free
    n = ctx.trials_or(cfg.trials, cfg.quick_trials)
    items = [(cfg, case, ctx.seed * 100_003 + 1000 * k + i) for k, case in enumerate(CASES) for i in range(n)]
    rows = map_trials(run_trial, items, ctx.jobs, desc="highway scenes")
    summary = {"trials": n}
    for case in CASES:
        r = [row for row in rows if row["case"] == case]
        for key in ("collision_free", "time_monotone", "unwarped_collision_free"):
            summary[f"{case}.{key}"] = float(np.mean([row[key] for row in r]))
        summary[f"{case}.median_start_error_m"] = float(np.median([row["start_error_m"] for row in r]))
        rng = np.random.default_rng(ctx.seed * 100_003 + 7)
        plot_case(ctx, case, cfg, random_test_cars(demos()[case], rng, cfg.speed_delta))
    return {"summary": summary, "training_collision_free": training, "trials": rows}


def main(argv=None):
    return scenario_main("highway_replanning", HighwayReplanningConfig, run, DESCRIPTION, argv)


if __name__ == "__main__":
    main()
