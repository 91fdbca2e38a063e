"""Grasping by analogy (dissertation Ch. 5, Sec. 5.3-5.4, Figs. 5.3-5.8, Tables 5.1-5.2).

The cell (:mod:`diagrams.grasping_cell`): the FANUC with the parallel gripper, a table, two depth cameras from either
side.  Per trial, an object of one of six families (:mod:`models.objects`) with random shape, size and
configuration rests at a random position and heading; then

1. segmentation: the empty-workspace capture as background mask, the cameras' clouds fused, 5 mm voxels, DBSCAN
   (:mod:`leafsystems.grasping.segmentation`); the largest cluster is the object (none: outcome ``no_object``);
2. classification: every source of the grasp database (``models/grasp_database.npz``, made by
   ``python -m models.make_grasp_database``) registered onto it by SPR, the least score of (5.6)-(5.8) with the
   distortion term (:mod:`leafsystems.grasping.classification`; every score above the threshold: ``unknown_family``);
3. transfer (5.3)-(5.5), rating (5.9), orientation search (5.10) with the fall-back to the next-rated grasp
   (:mod:`leafsystems.grasping.planner`; none feasible: ``no_feasible_grasp``, none valid: ``no_valid_grasp``);
4. execution: approach, close, lift 11 cm (:meth:`diagrams.grasping_cell.GraspingCell.execute_grasp`).  Success: the
   object rose ≥ ``success_lift`` and its pose in the gripper moved < ``max_slip_mm`` and < ``max_slip_deg`` during the
   lift.  A drop the cell can tell by itself (the wrist F/T sensor gained less than ``min_held_N`` of load in the
   lift) sends the arm home; the scene is captured, classified and planned again with the dropped grasp excluded,
   up to ``grasp_attempts`` grasps per object (``drops_detected`` per family).  Success is judged on the last
   attempt.

The same trials (the same captured cloud, the same scene) are repeated with the two baselines: classification and
transfer by rigid ICP (open3d: template matching) and by CPD (pycpd), each from the same rigid pre-alignment and
classified by the least score without the unknown-family threshold (a rigid template does not fit an articulated
object within it).  Classification accuracy and the confusion matrix (Fig. 5.7) come from the same trials.  Bad
inputs, once each: an empty workspace, a workspace with only a few stray points, an object out of reach, an object
of no family.

Camera faults (``cell.camera_faults``, :class:`leafsystems.sensing.camera_faults.CameraFaultConfig`, off by default;
off, the run is the one without them): each camera's frames are dropped at ``drop_rate``, from a seed per trial (the
config's seed, the run's, the family's and the trial's); the capture reads a camera again at its next frame, up to
``cell.capture_frames``, and fuses what arrived (:meth:`diagrams.grasping_cell.GraspingCell.capture`).
``summary.faults`` counts the dropped frames met, the captures that waited, those fused from one camera and those
with no cloud, the objects lifted, and ``survived``: the trials whose capture fused at least one camera's cloud, so
that the skill went on.  The lifted count without faults is the same command without the config
(``scenarios/grasping_frame_drop.yaml``).

Writes ``results.json`` (summary: ``classification_accuracy``, ``confusion`` (6 × 6, rows true), ``families.NAME.
{success_rate, spr_ms, points, transfer_error_mm}``, ``success_rate``, ``baselines.{icp,cpd}.{…the same…}``,
``ratings_example`` (Table 5.1), ``bad_inputs``), ``confusion.png`` (Fig. 5.7, all three methods),
``transferred_grasps.png`` (Fig. 5.8) and ``replay.html`` (the first trial: the cloud, the transferred grasps as
gripper outlines — green the executed one, yellow rated, red rejected — and the grasp).  Measured figures:
``docs/results.md``.
"""

import time
from dataclasses import dataclass, field, replace

import numpy as np

from diagrams.grasping_cell import GraspingCell, GraspingCellConfig
from leafsystems.grasping.classification import ClassifierConfig, classify
from leafsystems.grasping.database import GraspDatabase
from leafsystems.grasping.planner import PlannerConfig, plan_grasp
from leafsystems.grasping.segmentation import segment_objects
from models.objects import FAMILIES, distractor_object, object_grasps, rest_pose, sample_object, source_object
from scenarios._common import ScenarioContext, frame_camera, map_trials, save_figure, scenario_main

DESCRIPTION = ("Grasping by analogy (Ch. 5, Figs. 5.7/5.8, Tables 5.1/5.2): segmentation, SPR classification, grasp "
               "transfer, isotropy rating, orientation search, lift; vs rigid ICP and CPD.")


@dataclass
class GraspingConfig:
    """The cell, the skill's parameters, the trials (``trials`` per family) and the success criteria (SI units).

    ``placement_center`` / ``placement_half``: objects rest uniformly in that x-y box (m), at a uniform heading.
    ``cloud_noise``: Gaussian noise (m) on every fused point. ``baselines``: any of "icp", "cpd". ``database``: the
    grasp database file ("" = ``models/grasp_database.npz``). ``out_of_reach_xy``: where the out-of-reach bad input is
    placed (table and cameras are shifted along x with it, the cameras still calibrated). ``example_family``: whose
    first trial gives Table 5.1 and the replay.
    """

    cell: GraspingCellConfig = field(default_factory=GraspingCellConfig)
    classifier: ClassifierConfig = field(default_factory=ClassifierConfig)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    families: list[str] = field(default_factory=lambda: list(FAMILIES))
    grasp_attempts: int = 2  # grasps tried per object when the wrist sensor reports a drop (1: no retry)
    min_held_N: float = 0.1  # N: a lift that adds less load than this to the wrist sensor is a drop (about 10 g)
    trials: int = 20
    quick_trials: int = 1
    quick_families: list[str] = field(default_factory=lambda: ["wrench"])
    baselines: list[str] = field(default_factory=lambda: ["icp", "cpd"])
    quick_baselines: list[str] = field(default_factory=list)
    placement_center: list[float] = field(default_factory=lambda: [0.62, 0.0])
    placement_half: list[float] = field(default_factory=lambda: [0.08, 0.10])
    settle_time: float = 0.3
    cloud_noise: float = 0.0005
    success_lift: float = 0.10
    max_slip_mm: float = 5.0
    max_slip_deg: float = 5.0
    grip_force: float = 60.0
    database: str = ""
    bad_inputs: bool = True
    out_of_reach_xy: list[float] = field(default_factory=lambda: [1.15, 0.0])
    example_family: str = "manipulator"


def _database(cfg: GraspingConfig) -> GraspDatabase:
    from models.make_grasp_database import DEFAULT_PATH

    return GraspDatabase.load(cfg.database or DEFAULT_PATH)


def _capture(cell: GraspingCell, cfg: GraspingConfig, rng: np.random.Generator) -> tuple[list, dict]:
    """Background capture, the scene's fused cloud with noise, its clusters (largest first); and the capture's
    record (:meth:`GraspingCell.capture`)."""
    cell.capture_background()
    P, info = cell.capture()
    if cfg.cloud_noise > 0 and len(P):
        P = P + rng.normal(scale=cfg.cloud_noise, size=P.shape)
    return segment_objects(P, cfg.cell.segmentation), info


def _trial_faults(cfg: GraspingConfig, seed: int, family: str, k: int) -> GraspingConfig:
    """The config with the camera faults' seed drawn for this trial (faults off: ``cfg`` itself)."""
    fc = cfg.cell.camera_faults
    if not fc.enabled:
        return cfg
    s = int(np.random.SeedSequence([fc.seed, seed, FAMILIES.index(family), k]).generate_state(1)[0])
    return replace(cfg, cell=replace(cfg.cell, camera_faults=replace(fc, seed=s)))


def _method_cfg(cfg: GraspingConfig, method: str) -> ClassifierConfig:
    if method == "spr":
        return cfg.classifier
    return replace(cfg.classifier, method=method, unknown_threshold=float("inf"), family_thresholds=False)


def _transfer_error(plan, spec, X_WO) -> dict:
    """Distance (mm) of each transferred grasp centre to the true grasp of the same name on the test object, and the
    angle (deg) between their axes."""
    names, G = object_grasps(spec)
    G = np.einsum("ij,kjl->kil", X_WO, G)
    err, ang = {}, {}
    for i, n in enumerate(plan.names):
        if n in names:
            g = G[names.index(n)]
            err[n] = 1e3 * float(np.linalg.norm(plan.poses[i][:3, 3] - g[:3, 3]))
            ang[n] = float(np.degrees(np.arccos(np.clip(abs(plan.poses[i][:3, 0] @ g[:3, 0]), 0.0, 1.0))))
    return {"position_mm": err, "axis_deg": ang}


def _draw_plan(meshcat, cell: GraspingCell, plan, Y: np.ndarray, prefix: str = "grasping") -> None:
    """The cloud and every transferred grasp as a gripper outline (green executed, yellow rated, red rejected)."""
    from pydrake.geometry import Box, Rgba
    from pydrake.math import RigidTransform

    from leafsystems.grasping.refinement import gripper_boxes

    cell.draw_cloud(f"{prefix}/cloud", Y)
    for i, (X, r) in enumerate(zip(plan.poses, plan.ratings)):
        chosen = i == plan.chosen and plan.refined is not None
        X = plan.refined.X_WG if chosen else X
        rgba = Rgba(0.1, 0.8, 0.2, 0.8) if chosen else (Rgba(0.95, 0.8, 0.1, 0.5) if r.Q > 0 else
                                                          Rgba(0.9, 0.1, 0.1, 0.5))
        opening = plan.refined.opening if chosen else (r.width + 0.03 if np.isfinite(r.width) else 0.05)
        for j, (c, h) in enumerate(gripper_boxes(cell.geometry, min(opening, 0.11))):
            path = f"{prefix}/grasp_{i}_{plan.names[i]}/box_{j}"
            meshcat.SetObject(path, Box(*(2 * h)), rgba)
            meshcat.SetTransform(path, RigidTransform(X) @ RigidTransform(c))


def _execute(cell: GraspingCell, plan, cfg: GraspingConfig) -> dict:
    """The plan's refined grasp executed (:meth:`GraspingCell.execute_grasp`); its measured outcome."""
    r = plan.refined
    return cell.execute_grasp(r.waypoints, r.opening, plan.ratings[plan.chosen].width, force=cfg.grip_force)


def run_method(cell: GraspingCell, cfg: GraspingConfig, db: GraspDatabase, Y: np.ndarray, method: str, spec, X_WO,
               saved, meshcat=None) -> dict:
    """One method's classification, plan and execution on the captured cloud Y (the scene restored to ``saved``)."""
    t0 = time.perf_counter()
    c = classify(Y, db, _method_cfg(cfg, method), tz=cfg.cell.table_height)
    t1 = time.perf_counter()
    out = {"predicted": c.family, "scores_mm": [1e3 * float(v) for v in c.scores], "classify_s": t1 - t0,
           "register_ms": {f: 1e3 * m.register_s / max(m.registrations, 1) for f, m in c.matches.items()},
           "register_cpu_ms": {f: 1e3 * m.register_cpu_s / max(m.registrations, 1) for f, m in c.matches.items()},
           "success": False}
    if c.family is None:
        out["outcome"] = "unknown_family"
        return out
    m = c.matches[c.family]
    plan = plan_grasp(db[c.family], m.mapping, Y, cell.reachable, cfg.cell.table_height, cfg.planner, cell.geometry)
    out.update(plan_s=time.perf_counter() - t1, outcome=plan.outcome, names=plan.names,
               Q=[float(r.Q) for r in plan.ratings], reasons=[r.reason for r in plan.ratings],
               widths=[float(r.width) for r in plan.ratings], poses=plan.poses.tolist(),
               moment_arm_mm=[1e3 * float(r.moment_arm) for r in plan.ratings],
               chosen=plan.names[plan.chosen] if plan.chosen >= 0 else None)
    if spec is not None and c.family == spec.family:
        out["transfer"] = _transfer_error(plan, spec, X_WO)
    if meshcat is not None:
        _draw_plan(meshcat, cell, plan, Y)
    if plan.refined is None:
        return out
    cell.restore_state(saved)
    r = plan.refined
    ex = _execute(cell, plan, cfg)
    out.update(execution=ex, refine_cost=float(r.cost), refine_shift_mm=1e3 * r.shift, refine_tested=r.tested)
    # A drop the cell can tell (the wrist sensor gained no load in the lift): back home, look again, and try the
    # next grasp of the new plan (the dropped one excluded), up to grasp_attempts in all.
    tried, drops = [plan.names[plan.chosen]], 0
    while ex["reached"] and ex.get("held_N", np.inf) < cfg.min_held_N and len(tried) < cfg.grasp_attempts:
        drops += 1
        cell.return_home()
        clusters, _ = _capture(cell, cfg, np.random.default_rng(len(tried)))
        if not clusters:
            break
        Y2 = clusters[0]
        c2 = classify(Y2, db, _method_cfg(cfg, method), tz=cfg.cell.table_height)
        if c2.family is None:
            break
        plan2 = plan_grasp(db[c2.family], c2.matches[c2.family].mapping, Y2, cell.reachable, cfg.cell.table_height,
                           cfg.planner, cell.geometry, exclude=tried if c2.family == c.family else ())
        if plan2.refined is None:
            break
        ex = _execute(cell, plan2, cfg)
        tried.append(plan2.names[plan2.chosen])
        out["execution"] = ex
    out.update(attempts=tried, drops_detected=drops)
    ok = (ex["reached"] and ex["rise"] >= cfg.success_lift and ex["slip_mm"] < cfg.max_slip_mm
          and ex["slip_deg"] < cfg.max_slip_deg)
    out["success"] = bool(ok)
    out["outcome"] = "lifted" if ok else ("not_reached" if not ex["reached"] else "dropped_or_slipped")
    return out


def _scene(cfg: GraspingConfig, spec, xy, yaw, meshcat=None) -> GraspingCell:
    cell = GraspingCell(cfg.cell, spec, meshcat)
    if spec is not None:
        cell.place_object(rest_pose(xy, yaw, cfg.cell.table_height))
    cell.advance(cfg.settle_time)
    return cell


def run_trial(item, meshcat=None) -> dict:
    """One object: capture, segment, then every method on the same cloud and scene."""
    family, k, seed, cfg, methods = item
    cfg = _trial_faults(cfg, seed, family, k)
    rng = np.random.default_rng([seed, FAMILIES.index(family), k])
    spec = sample_object(family, rng)
    xy = np.asarray(cfg.placement_center) + rng.uniform(-1.0, 1.0, 2) * np.asarray(cfg.placement_half)
    yaw = float(rng.uniform(-np.pi, np.pi))
    db = _database(cfg)
    cell = _scene(cfg, spec, xy, yaw, meshcat)
    clusters, capture = _capture(cell, cfg, rng)
    X_WO = cell.object_pose().GetAsMatrix4()
    res = {"family": family, "k": k, "params": {a: float(b) for a, b in spec.params.items()}, "xy": xy.tolist(),
           "yaw": yaw, "mass": spec.mass(), "methods": {}, "capture": capture}
    if not clusters:
        res["points"] = 0
        res["methods"] = {m: {"outcome": "no_object", "predicted": None, "success": False} for m in methods}
        return res
    Y = clusters[0]
    res["points"] = len(Y)
    res["cloud"] = Y
    saved = cell.save_state()
    for i, method in enumerate(methods):
        if meshcat is not None and i == 0:
            viz = cell.station.GetSubsystemByName("meshcat_visualizer")
            viz.StartRecording()
            res["methods"][method] = run_method(cell, cfg, db, Y, method, spec, X_WO, saved, meshcat)
            viz.StopRecording()
            viz.PublishRecording()
            cell = _scene(cfg, spec, xy, yaw)  # the other methods in a cell that does not draw
            _capture(cell, cfg, np.random.default_rng(0))
            saved = cell.save_state()
        else:
            res["methods"][method] = run_method(cell, cfg, db, Y, method, spec, X_WO, saved)
    return res


def bad_inputs(cfg: GraspingConfig) -> dict:
    """The outcomes of the four bad inputs (module docstring), each a string."""
    db = _database(cfg)
    rng = np.random.default_rng(0)
    out = {}
    cell = _scene(cfg, None, None, 0.0)
    out["empty_workspace"] = "no_object" if not _capture(cell, cfg, rng)[0] else "object found"
    stray = np.r_[cfg.placement_center, 0.02] + rng.uniform(-1.0, 1.0, (25, 3)) * [0.15, 0.15, 0.015]
    out["stray_points"] = "no_object" if not segment_objects(stray, cfg.cell.segmentation) else "object found"
    # out of reach: the workspace (table, cameras) extended so that the cameras see the far object
    dx = float(cfg.out_of_reach_xy[0]) - float(cfg.placement_center[0])
    far = replace(cfg, cell=replace(
        cfg.cell, table_center=[cfg.cell.table_center[0] + dx / 2, cfg.cell.table_center[1]],
        table_size=[cfg.cell.table_size[0] + dx, cfg.cell.table_size[1]],
        cameras=[replace(c, eye=[c.eye[0] + dx, *c.eye[1:]], target=[c.target[0] + dx, *c.target[1:]])
                 for c in cfg.cell.cameras],
        segmentation=replace(cfg.cell.segmentation, workspace_hi=[cfg.cell.segmentation.workspace_hi[0] + dx,
                                                                  *cfg.cell.segmentation.workspace_hi[1:]])))
    for name, c, spec, xy in (("out_of_reach", far, source_object("wrench"), cfg.out_of_reach_xy),
                              ("unknown_family", cfg, distractor_object(), cfg.placement_center)):
        cell = _scene(c, spec, xy, 0.3)
        clusters = _capture(cell, c, rng)[0]
        if not clusters:
            out[name] = "no_object"
            continue
        r = run_method(cell, c, db, clusters[0], "spr", None, None, cell.save_state())
        out[name] = r["outcome"]
        out[f"{name}_scores_mm"] = r["scores_mm"]
    return out


def _aggregate(results: list, method: str, families: list) -> dict:
    fams = {}
    conf = np.zeros((len(FAMILIES), len(FAMILIES)), int)
    rejected = 0
    for r in results:
        m = r["methods"].get(method)
        if m is None:
            continue
        if m["predicted"] is None:
            rejected += 1
        else:
            conf[FAMILIES.index(r["family"]), FAMILIES.index(m["predicted"])] += 1
    n = sum(1 for r in results if method in r["methods"])
    for f in families:
        rs = [r for r in results if r["family"] == f and method in r["methods"]]
        ms = [r["methods"][method] for r in rs]
        te = [v for m in ms if "transfer" in m for v in m["transfer"]["position_mm"].values()]
        reg = [m["register_ms"][m["predicted"]] for m in ms if m.get("predicted")]
        cpu = [m["register_cpu_ms"][m["predicted"]] for m in ms if m.get("predicted")]
        fams[f] = {"success_rate": float(np.mean([m["success"] for m in ms])) if ms else float("nan"),
                   "successes": int(sum(m["success"] for m in ms)), "trials": len(ms),
                   "spr_ms" if method == "spr" else "register_ms": float(np.mean(reg)) if reg else float("nan"),
                   "spr_cpu_ms" if method == "spr" else "register_cpu_ms": float(np.mean(cpu)) if cpu else float("nan"),
                   "points": float(np.mean([r["points"] for r in rs])) if rs else float("nan"),
                   "transfer_error_mm": float(np.median(te)) if te else float("nan"),
                   "drops_detected": int(sum(m.get("drops_detected", 0) for m in ms)),
                   "outcomes": {o: sum(1 for m in ms if m["outcome"] == o) for o in sorted({m["outcome"] for m in ms})}}
    rates = [fams[f]["success_rate"] for f in families]
    return {"classification_accuracy": float(np.trace(conf)) / max(n, 1), "confusion": conf.tolist(),
            "rejected_as_unknown": rejected, "families": fams, "success_rate": float(np.mean(rates)),
            "successes_per_20": 20.0 * float(np.mean(rates))}


def _fault_summary(cfg: GraspingConfig, results: list) -> dict:
    """``summary.faults``: the captures under camera faults and the SPR method's lifted count (module docstring)."""
    caps = [r["capture"] for r in results]
    n_cam = len(cfg.cell.cameras)
    return {"drop_rate": cfg.cell.camera_faults.drop_rate, "captures": len(caps),
            "dropped_frames": int(sum(c["dropped"] for c in caps)),
            "captures_waited": int(sum(c["frames"] > 1 for c in caps)),
            "captures_fewer_cameras": int(sum(0 < c["cameras"] < n_cam for c in caps)),
            "captures_no_cloud": int(sum(c["cameras"] == 0 for c in caps)),
            "lifted": int(sum(r["methods"]["spr"]["success"] for r in results)), "trials": len(results),
            "survived": int(sum(c["cameras"] > 0 for c in caps))}


def _plot_confusion(summaries: dict, ctx: ScenarioContext) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(summaries), figsize=(5.2 * len(summaries), 4.8))
    axes = np.atleast_1d(axes)
    for ax, (method, s) in zip(axes, summaries.items()):
        C = np.array(s["confusion"])
        ax.imshow(C, cmap="Blues")
        for i in range(C.shape[0]):
            for j in range(C.shape[1]):
                ax.text(j, i, str(C[i, j]), ha="center", va="center", color="k" if C[i, j] < C.max() / 2 else "w")
        ax.set_xticks(range(len(FAMILIES)), FAMILIES, rotation=45, ha="right")
        ax.set_yticks(range(len(FAMILIES)), FAMILIES)
        ax.set_xlabel("predicted")
        ax.set_ylabel("true")
        ax.set_title(f"{method}: accuracy {100 * s['classification_accuracy']:.1f} %")
    save_figure(fig, ctx, "confusion.png")


def _plot_grasps(results: list, ctx: ScenarioContext) -> None:
    """Fig. 5.8: per family, the first trial's cloud (top view) and its transferred grasps (axis segments; green
    the executed one, orange the other rated ones, red the rejected ones)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    firsts = {}
    for r in results:
        if r["family"] not in firsts and "cloud" in r:
            firsts[r["family"]] = r
    if not firsts:
        return
    fig, axes = plt.subplots(1, len(firsts), figsize=(4.0 * len(firsts), 4.2))
    axes = np.atleast_1d(axes)
    for ax, (f, r) in zip(axes, firsts.items()):
        Y = np.asarray(r["cloud"])
        ax.scatter(Y[:, 0], Y[:, 1], s=2, c=Y[:, 2], cmap="viridis")
        m = r["methods"]["spr"]
        for i, n in enumerate(m.get("names", [])):
            X = np.asarray(m["poses"][i])
            a = X[:3, 0] * (m["widths"][i] / 2 + 0.01 if np.isfinite(m["widths"][i]) else 0.02)
            col = "g" if n == m.get("chosen") else ("orange" if m["Q"][i] > 0 else "r")
            ax.plot([X[0, 3] - a[0], X[0, 3] + a[0]], [X[1, 3] - a[1], X[1, 3] + a[1]], "-", color=col, lw=2)
            ax.text(X[0, 3], X[1, 3], f"{n}\nQ={m['Q'][i]:.4f}", fontsize=6)
        ax.set_aspect("equal")
        ax.set_title(f"{f}: {m['outcome']}")
        ax.set_xlabel("x (m)")
    save_figure(fig, ctx, "transferred_grasps.png")


def run(cfg: GraspingConfig, ctx: ScenarioContext) -> dict:
    families = cfg.quick_families if ctx.quick else cfg.families
    for f in families:
        if f not in FAMILIES:
            raise ValueError(f"families: unknown family {f!r}, expected some of {FAMILIES}")
    if isinstance(cfg.grasp_attempts, bool) or not isinstance(cfg.grasp_attempts, int) or cfg.grasp_attempts < 1:
        raise ValueError(f"grasp_attempts must be an integer >= 1, got {cfg.grasp_attempts!r}")
    if not (np.isfinite(cfg.min_held_N) and cfg.min_held_N >= 0):
        raise ValueError(f"min_held_N must be a finite number >= 0 (N), got {cfg.min_held_N!r}")
    methods = ["spr"] + list(cfg.quick_baselines if ctx.quick else cfg.baselines)
    for m in methods[1:]:
        if m not in ("icp", "cpd"):
            raise ValueError(f"baselines: unknown method {m!r}, expected 'icp' and/or 'cpd'")
    _database(cfg)  # fail early with the command that makes it
    n = ctx.trials_or(cfg.trials, cfg.quick_trials)
    items = [(f, k, ctx.seed, cfg, methods) for f in families for k in range(n)]
    first = next((i for i, it in enumerate(items) if it[0] == cfg.example_family), 0)
    items = [items[first]] + items[:first] + items[first + 1:]
    meshcat = ctx.recording_meshcat()
    frame_camera(meshcat, [*cfg.placement_center, 0.05], (0.35, -0.75, 0.45))
    results = map_trials(run_trial, items, ctx.jobs, desc="grasp trials", first_meshcat=meshcat)
    bad = bad_inputs(cfg) if cfg.bad_inputs else {}
    summaries = {m: _aggregate(results, m, families) for m in methods}
    spr = summaries["spr"]
    ex = results[0]["methods"]["spr"]
    summary = {
        "classification_accuracy": spr["classification_accuracy"], "confusion": spr["confusion"],
        "rejected_as_unknown": spr["rejected_as_unknown"],
        "families": spr["families"], "success_rate": spr["success_rate"], "successes_per_20": spr["successes_per_20"],
        "spr_ms": float(np.nanmean([v["spr_ms"] for v in spr["families"].values()])),
        "spr_cpu_ms": float(np.nanmean([v["spr_cpu_ms"] for v in spr["families"].values()])),
        "points": float(np.nanmean([v["points"] for v in spr["families"].values()])),
        "baselines": {m: s for m, s in summaries.items() if m != "spr"},
        "ratings_example": {"family": results[0]["family"], "names": ex.get("names"), "Q": ex.get("Q"),
                            "reasons": ex.get("reasons"), "chosen": ex.get("chosen")},
        "bad_inputs": bad,
        "trials_per_family": n,
        **({"faults": _fault_summary(cfg, results)} if cfg.cell.camera_faults.enabled else {}),
        "targets": {"classification_accuracy": 0.98, "successes_per_20": 19.5, "spr_ms": 150.0},
    }
    _plot_confusion(summaries, ctx)
    _plot_grasps(results, ctx)
    for r in results:
        r.pop("cloud", None)
    return {"summary": summary, "trials": results}


def main(argv=None):
    return scenario_main("grasping", GraspingConfig, run, DESCRIPTION, argv)


if __name__ == "__main__":
    main()
