"""Wire-harness assembly with failure detection (dissertation Sec. 6.3, Fig. 6.19).

The cell of :mod:`diagrams.wire_harness_rig`: a 1 m wire (the 50-link limp rope) on a board with four U-clip
fixtures along a random zig-zag route, its connector end held, a hand routing it into the fixtures in order, the
overhead depth camera and the SPR observer started from its first cloud.  After every placement the skill checks the
observer's estimate (:mod:`leafsystems.deformable.harness`): each routed fixture seated (the estimate passes within
``seat_tolerance`` of the slot centre, below the posts' tops), each span not loose (its length along the estimate at
most ``slack_ratio`` times the straight distance); the first failed fixture is redone.

Trials cycle through three kinds of planted failure, at a random fixture: none, a **drop** (the wire laid
``drop_offset`` beside the slot) and a **slack** span (``slack_length`` more wire taken into it).  Every check is
scored against the same verdicts on the simulated rope: a fixture-check whose truth is failed counts as detected if
the estimate flags it, a truth-OK one flagged is a false alarm.  Success: every fixture seated, no span loose, at the
end (truth), and no link tension above the rope's limit.  Baseline: the same trials routed open loop
(``max_redos: 0``, the checks only recorded).

Writes ``results.json`` (``summary.{success_rate, baseline.success_rate, detection.{planted, planted_detected,
natural_failures, natural_detected, false_alarms, fixture_checks}, redos_mean, ...}``, per trial every check),
``harness.png`` (board, fixtures, final estimate and wire of the first trial of each kind) and ``replay.html`` (the
first trial with a planted drop run again with Meshcat).  Measured figures: ``docs/results.md``.
"""

from dataclasses import dataclass, replace

import numpy as np

from diagrams.wire_harness_rig import PLANTS, HarnessConfig, harness_trial
from models.wire_board import BoardLayout
from scenarios._common import ScenarioContext, frame_camera, map_trials, save_figure, scenario_main

DESCRIPTION = ("Wire harness (Fig. 6.19): a wire routed into four fixtures, the SPR observer's estimate checked for "
               "seated fixtures and loose spans, failed fixtures redone; planted drops and slack; against open loop.")


@dataclass
class WireHarnessConfig(HarnessConfig):
    """The cell and skill (:class:`diagrams.wire_harness_rig.HarnessConfig`) and the trials'."""

    trials: int = 20
    quick_trials: int = 1
    quick_fixtures: int = 2
    baseline: bool = True  # also run every trial open loop (max_redos 0)


def _plants(n: int, fixtures: int, seed: int) -> list:
    """Trial k's planted failure: kind ``PLANTS[k % 3]`` at a uniformly random fixture (quick: a drop at the last)."""
    rng = np.random.default_rng([seed, 11])
    return [(PLANTS[k % 3], int(rng.integers(0, fixtures))) for k in range(n)]


def _score(trials: list) -> dict:
    """Detection over every (check, routed fixture) pair: planted failures (the fixture the plant was made at, at the
    check right after it, when the truth there is failed; a plant that left the truth OK is counted in
    ``plants_without_failure`` and scored as any other pair), other true failures, false alarms."""
    planted = planted_hit = natural = natural_hit = false_alarm = pairs = ineffective = 0
    missed = []
    for t in trials:
        for c in t["checks"]:
            for k in range(c["routed"]):
                est_fail = not (c["est_seated"][k] and not c["est_loose"][k])
                true_fail = not (c["true_seated"][k] and not c["true_loose"][k])
                pairs += 1
                ineffective += c["planted"] != "none" and k == c["placed"] and not true_fail
                if c["planted"] != "none" and k == c["placed"] and true_fail:
                    planted += 1
                    planted_hit += est_fail
                    if not est_fail:
                        missed.append({"seed": t["seed"], "fixture": k, "kind": c["planted"]})
                elif true_fail:
                    natural += 1
                    natural_hit += est_fail
                    if not est_fail:
                        missed.append({"seed": t["seed"], "fixture": k, "kind": "natural"})
                elif est_fail:
                    false_alarm += 1
    return {"planted": planted, "planted_detected": planted_hit, "natural_failures": natural,
            "natural_detected": natural_hit, "false_alarms": false_alarm, "fixture_checks": pairs, "missed": missed,
            "plants_without_failure": ineffective}


def _plot(trials: list, cfg: WireHarnessConfig, ctx: ScenarioContext) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    shown = [next(t for t in trials if t["plant"][0] == kind) for kind in PLANTS
             if any(t["plant"][0] == kind for t in trials)]
    fig, axes = plt.subplots(1, len(shown), figsize=(4.6 * len(shown), 3.4), squeeze=False)
    for ax, t in zip(axes[0], shown):
        S = np.asarray(t["slots"])
        ax.plot(*np.vstack([cfg.anchor, S]).T, ":", color="0.6", label="route")
        normals = BoardLayout(np.asarray(cfg.anchor), S, np.asarray(t["axes"])).normals
        posts = np.concatenate([S + sgn * cfg.fixture.post_offset * normals for sgn in (1, -1)])
        ax.plot(*posts.T, "o", color="0.3", ms=4, label="fixture posts")
        ax.plot(*np.asarray(t["final_truth"])[:, :2].T, "-", color="tab:orange", lw=3, alpha=0.6, label="wire")
        ax.plot(*np.asarray(t["final_estimate"])[:, :2].T, ".-", color="tab:blue", ms=3, label="estimate")
        kind, at = t["plant"]
        ax.set_title(f"planted {kind}{'' if kind == 'none' else f' at fixture {at}'}: "
                     f"{'assembled' if t['success'] else 'failed'}, {t['redos']} redo(s)", fontsize=8)
        ax.set_aspect("equal")
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=7)
    save_figure(fig, ctx, "harness.png")


def run(cfg: WireHarnessConfig, ctx: ScenarioContext) -> dict:
    if ctx.quick:
        cfg = replace(cfg, fixtures=min(cfg.fixtures, cfg.quick_fixtures))
    n = ctx.trials_or(cfg.trials, cfg.quick_trials)
    plants = _plants(n, cfg.fixtures, ctx.seed)
    if ctx.quick:
        plants = [("drop", cfg.fixtures - 1)] * n
    items = [(cfg, ctx.seed * 1000 + k, plants[k], None) for k in range(n)]
    if cfg.baseline:
        items += [(replace(cfg, max_redos=0), ctx.seed * 1000 + k, plants[k], None) for k in range(n)]
    res = map_trials(harness_trial, items, ctx.jobs, desc="harness trials")
    trials, base = res[:n], res[n:]
    _plot(trials, cfg, ctx)
    replay = None
    meshcat = ctx.recording_meshcat()
    if meshcat is not None:
        k = next((i for i, p in enumerate(plants) if p[0] == "drop"), 0)
        frame_camera(meshcat, [0.0, 0.0, 0.0], (0.0, -0.9, 0.9))
        r = harness_trial((cfg, ctx.seed * 1000 + k, plants[k], meshcat))
        replay = {"trial": k, "plant": r["plant"], "success": r["success"]}
    det = _score(trials)
    by_kind = {kind: [t for t in trials if t["plant"][0] == kind] for kind in PLANTS}
    summary = {
        "success_rate": float(np.mean([t["success"] for t in trials])),
        "assembled": int(sum(t["success"] for t in trials)), "trials": n,
        "by_plant": {kind: {"trials": len(ts), "assembled": int(sum(t["success"] for t in ts))}
                     for kind, ts in by_kind.items() if ts},
        "detection": det,
        "all_planted_detected": det["planted_detected"] == det["planted"],
        "no_false_alarm": det["false_alarms"] == 0,
        "redos_mean": float(np.mean([t["redos"] for t in trials])),
        "final_estimate_error_mm": float(np.nanmean([t["final_error_mm"] for t in trials])),
        "simulation_failures": [{"seed": t["seed"], "error": t["error"]} for t in trials if t["error"]],
        "max_tension_N": float(max(t["max_tension_N"] for t in trials)),
        "missed_grasps": int(sum(t["missed_grasps"] for t in trials)),
        "observer_restarts": int(sum(t["observer_restarts"] for t in trials)),
        "wall_s_per_trial": float(np.mean([t["wall_s"] for t in trials])),
        "fixtures": cfg.fixtures, "seat_tolerance_m": cfg.seat_tolerance, "slack_ratio": cfg.slack_ratio,
    }
    if base:
        summary["baseline"] = {"name": "open loop (max_redos 0)",
                               "success_rate": float(np.mean([t["success"] for t in base])),
                               "assembled": int(sum(t["success"] for t in base)), "detection": _score(base)}
    strip = ("final_truth", "final_estimate")
    return {"summary": summary, "trials": [{k: v for k, v in t.items() if k not in strip} for t in trials],
            "baseline_trials": [{k: v for k, v in t.items() if k not in strip} for t in base], "replay": replay}


def main(argv=None):
    return scenario_main("wire_harness", WireHarnessConfig, run, DESCRIPTION, argv)


if __name__ == "__main__":
    main()
