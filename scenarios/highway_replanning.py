"""Trajectory re-planning in configuration-time space (dissertation Sec. 7.3, Figs. 7.7-7.10): a car on a highway.

The ego car (2 DOF: x along the road, y across it) follows a demonstrated trajectory among other cars that drive at
constant speeds in their lanes.  Configuration-time space is (x, y, t); it is registered in the frame moving with
the ego's demonstrated speed v_0 and scaled per axis::

    ξ = ((x - v_0 t) / L_x,  y / L_y,  t / L_t)

(the other cars' occupancy is then a set of slanted tubes whose slope is their speed relative to v_0).  Point sets:
each other car's footprint outline at ``occupancy_dt`` intervals (its occupancy in (x, y, t)), plus the two road
edges sampled over the same (x - v_0 t, t) window, which pins the lanes.  A test scene changes the other cars'
speeds; SPR (:func:`leafsystems.registration.spr.register`, the full non-rigid field) maps the training occupancy
onto the test occupancy, and the demonstrated trajectory's samples (x, y, t) are mapped through the same T (Sec. 7.3:
the trajectory is transformed "as before", (7.1)).  The maths and checks are in
:mod:`leafsystems.replanning.config_time`, the scenes in :mod:`models.highway`.

Checks of each warped trajectory:

* ``time_monotone``: t' strictly increases along the densely sampled (``check_dt``) demonstration — a warp that
  goes back in time is not a trajectory (it is reported, never used);
* ``collision_free``: the ego's footprint (a rectangle turned to the heading of its velocity) does not overlap any
  other car's footprint at any time of a 10 ms grid over the warped trajectory's time span (separating-axis test),
  and the trajectory stays on the road;
* ``start_error_m``, ``goal_error_m`` (:func:`leafsystems.replanning.config_time.end_errors`): how far the
  trajectory starts from where the ego is at t = 0 ((x, y, t) = 0) and how far it ends from its goal lane's centre.
  T moves the start by metres (``raw_start_error_m``, reported: the ego's initial footprint is registered in both
  scenes as an anchor, which does not hold it); with ``pin_ends`` (default) the warped trajectory is blended onto the
  true start and the goal lane over ``blend_time`` at each end (:func:`~leafsystems.replanning.config_time.pin_ends`).
  A trajectory off by more than ``end_tolerance`` at either end is a failure.

Cases (Figs. 7.8-7.10): ``overtaking`` (pass a slower car in the ego lane and return), ``lane_switch`` (leave the
lane of a slow car into the gap between two cars in the left lane), ``lane_switch_return`` (wait for a faster car
in the left lane to pass, switch behind it, pass a slow car, return).  ``summary``: per case the
``success`` rate (time-monotone, collision-free and both ends within ``end_tolerance``), the ``collision_free`` and
``time_monotone`` rates over randomised speeds, ``unwarped_collision_free`` (the demonstration replayed unchanged in
the test scene, whose ends are exact) for comparison, and ``median_raw_start_error_m``.  Writes
``results.json`` (that ``summary``, the training checks and every trial's row), ``CASE.png`` (training and test
scenes in configuration-time space, snapshots of the test scene) and ``replay.html`` (:func:`replay`: each case's
plotted test scene driven in time, the demonstrated and the warped ego among the other cars).  Measured figures:
``docs/results.md``; the failures: ``docs/notes/replanning.md``.
"""

from dataclasses import dataclass, field

import numpy as np

from leafsystems.registration.params import SprParams
from leafsystems.replanning.config_time import check_trajectory, end_errors, pin_ends, to_registration_frame, transfer
from models.highway import (LANE_WIDTH, Car, HighwayConfig, car_positions, demo_trajectory, demos, occupancy_points,
                            random_test_cars)
from scenarios._common import ScenarioContext, frame_camera, map_trials, save_figure, scenario_main

DESCRIPTION = "Highway trajectory re-planning in configuration-time space by SPR (Sec. 7.3, Figs. 7.8-7.10)."

CASES = ("overtaking", "lane_switch", "lane_switch_return")


@dataclass
class HighwayReplanningConfig(HighwayConfig):
    spr: SprParams = field(default_factory=SprParams)
    trials: int = 50
    quick_trials: int = 5
    pin_ends: bool = True  # blend the warp onto the ego's true start and its goal lane (module docstring)
    blend_time: float = 1.0  # s along the demonstration, at each end
    end_tolerance: float = 0.05  # m: a trajectory whose start or goal is off by more is a failure


def warped(demo, cars, cfg: HighwayReplanningConfig, t: np.ndarray):
    """The demonstration sampled at t warped into the scene with ``cars`` (:func:`transfer`), its ends pinned with
    ``cfg.pin_ends``: (P (K, 3), P before pinning, SprResult)."""
    P_raw, res = transfer(demo, cars, cfg, t, cfg.spr)
    return (pin_ends(P_raw, t, demo, cfg.blend_time) if cfg.pin_ends else P_raw), P_raw, res


def run_trial(item) -> dict:
    """One randomised test scene of one case (module-level for the process pool)."""
    cfg, case, seed = item
    demo = demos()[case]
    cars = random_test_cars(demo, np.random.default_rng(seed), cfg.speed_delta)
    t_dense = np.arange(0.0, cfg.horizon + 1e-9, cfg.check_dt)
    P, P_raw, res = warped(demo, cars, cfg, t_dense)
    check = check_trajectory(P, cars, cfg)
    plain = check_trajectory(demo_trajectory(demo, t_dense), cars, cfg)
    start, goal = end_errors(P, demo)
    ends_ok = start <= cfg.end_tolerance and goal <= cfg.end_tolerance
    return {"case": case, "seed": seed, "speeds": [c.speed for c in cars],
            "success": bool(check.time_monotone and check.collision_free and ends_ok),
            "time_monotone": check.time_monotone, "collision_free": check.collision_free,
            "collisions": check.collisions, "min_dt_s": check.min_dt, "start_error_m": start, "goal_error_m": goal,
            "raw_start_error_m": end_errors(P_raw, demo)[0], "raw_goal_error_m": end_errors(P_raw, demo)[1],
            "unwarped_collision_free": plain.collision_free, "spr_iterations": res.iterations}


# ------------------------------------------------------------------------------------------------------------------
# Plots and the scenario


def plot_case(ctx: ScenarioContext, case: str, cfg: HighwayReplanningConfig, cars: list[Car]) -> tuple:
    """CASE.png: training and test scenes in configuration-time space (ξ frame), and the test scene's x-y plane.
    Returns the demonstration's and the warped trajectory's samples (x, y, t) and the warped one's check."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    demo = demos()[case]
    t = np.arange(0.0, cfg.horizon + 1e-9, cfg.demo_dt)
    P_demo = demo_trajectory(demo, t)
    P_warp = warped(demo, cars, cfg, t)[0]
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
    return P_demo, P_warp, check


ROAD_X = (-90.0, 90.0)  # m, the replay's road in the frame moving with v_0
CASE_SPACING = 14.0  # m across the road between the replay's cases
CAR_HEIGHT = 1.4  # m


def replay(ctx: ScenarioContext, cfg: HighwayReplanningConfig, scenes: dict) -> None:
    """Records each case's test scene (``scenes[case] = (cars, P_demo, P_warp, check)``, one road per case side by
    side, ``/highway/CASE``) at ``demo_dt`` over the horizon, drawn in the frame moving with the demonstrated ego
    speed v_0 (x - v_0 t: the road stays in view; its centre-line dashes move back at v_0): the other cars (grey
    boxes, ``…/car_J``) in their lanes, the demonstrated ego replayed unchanged (red, ``…/ego_demonstrated``) and
    the warped one (green, ``…/ego_warped``, only when its time is monotone), each turned to the heading of its
    velocity."""
    meshcat = ctx.recording_meshcat()
    if meshcat is None:
        return
    from pydrake.geometry import Box, Rgba
    from pydrake.math import RigidTransform, RollPitchYaw

    L, W = cfg.car_length, cfg.car_width
    t = np.arange(0.0, cfg.horizon + 1e-9, cfg.demo_dt)
    dash, period = 3.0, 12.0
    meshcat.StartRecording(frames_per_second=1.0 / cfg.demo_dt)
    for ci, (case, (cars, P_demo, P_warp, check)) in enumerate(scenes.items()):
        base = f"/highway/{case}"
        v0 = demos()[case].speed
        meshcat.SetTransform(base, RigidTransform([0.0, -ci * CASE_SPACING, 0.0]))
        length = ROAD_X[1] - ROAD_X[0]
        meshcat.SetObject(f"{base}/road", Box(length, 3 * LANE_WIDTH, 0.1), Rgba(0.3, 0.3, 0.32, 1.0))
        meshcat.SetTransform(f"{base}/road", RigidTransform([np.mean(ROAD_X), LANE_WIDTH / 2, -0.06]))
        for j, y in enumerate((-LANE_WIDTH / 2, 1.5 * LANE_WIDTH)):
            meshcat.SetObject(f"{base}/edge_{j}", Box(length, 0.2, 0.02), Rgba(0.95, 0.95, 0.95, 1.0))
            meshcat.SetTransform(f"{base}/edge_{j}", RigidTransform([np.mean(ROAD_X), y, 0.0]))
        for j, x in enumerate(np.arange(ROAD_X[0], ROAD_X[1] - period, period)):
            meshcat.SetObject(f"{base}/dashes/{j:02d}", Box(dash, 0.15, 0.02), Rgba(0.95, 0.95, 0.95, 1.0))
            meshcat.SetTransform(f"{base}/dashes/{j:02d}", RigidTransform([x + period / 2, LANE_WIDTH / 2, 0.0]))
        bodies = {f"car_{j}": (np.column_stack([c.x0 + c.speed * t, np.full_like(t, c.lane * LANE_WIDTH)]),
                               Rgba(0.6, 0.6, 0.6, 1.0)) for j, c in enumerate(cars)}
        bodies["ego_demonstrated"] = (P_demo[:, :2], Rgba(0.9, 0.15, 0.1, 0.45))
        if check.time_monotone:
            xy = np.column_stack([np.interp(t, P_warp[:, 2], P_warp[:, 0]), np.interp(t, P_warp[:, 2], P_warp[:, 1])])
            bodies["ego_warped"] = (xy, Rgba(0.1, 0.7, 0.2, 1.0))
        for name, (xy, color) in bodies.items():
            meshcat.SetObject(f"{base}/{name}", Box(L, W, CAR_HEIGHT), color)
            d = np.gradient(xy, t, axis=0)
            for k, tk in enumerate(t):
                X = RigidTransform(RollPitchYaw(0.0, 0.0, np.arctan2(d[k, 1], d[k, 0])),
                                   [xy[k, 0] - v0 * tk, xy[k, 1], CAR_HEIGHT / 2])
                meshcat.SetTransform(f"{base}/{name}", X, float(tk))
        for k, tk in enumerate(t):
            meshcat.SetTransform(f"{base}/dashes", RigidTransform([-((v0 * tk) % period), 0.0, 0.0]), float(tk))
    meshcat.StopRecording()
    meshcat.PublishRecording()
    # a scene of ~100 m: Meshcat's grid and axes (metres at the origin) off, the ambient light up (its point lights
    # sit a few metres from the origin)
    meshcat.SetProperty("/Grid", "visible", False)
    meshcat.SetProperty("/Axes", "visible", False)
    meshcat.SetProperty("/Lights/AmbientLight/<object>", "intensity", 1.0)
    frame_camera(meshcat, [15.0, -CASE_SPACING * (len(scenes) - 1) / 2, 0.0], (-45.0, -10.0, 32.0))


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
    scenes = {}
    for case in CASES:
        r = [row for row in rows if row["case"] == case]
        for key in ("success", "collision_free", "time_monotone", "unwarped_collision_free"):
            summary[f"{case}.{key}"] = float(np.mean([row[key] for row in r]))
        for key in ("start_error_m", "goal_error_m", "raw_start_error_m", "raw_goal_error_m"):
            summary[f"{case}.median_{key}"] = float(np.median([row[key] for row in r]))
        rng = np.random.default_rng(ctx.seed * 100_003 + 7)
        cars = random_test_cars(demos()[case], rng, cfg.speed_delta)
        scenes[case] = (cars, *plot_case(ctx, case, cfg, cars))
    replay(ctx, cfg, scenes)
    return {"summary": summary, "training_collision_free": training, "trials": rows}


def main(argv=None):
    return scenario_main("highway_replanning", HighwayReplanningConfig, run, DESCRIPTION, argv)


if __name__ == "__main__":
    main()
