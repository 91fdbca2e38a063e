"""Auto-alignment from three-point contact (Ch. 2): calibration of μ (Fig. 2.7), then alignment trials on random holes
(Fig. 2.8, 2.9) in the FANUC station.

Each trial (:func:`diagrams.alignment_cell.alignment_trial`) builds the station with the hole block welded at a random
tilt (``HoleConfig.rpy_deg``) and azimuth; a scripted lead-through (the only part that knows the hole) places the arm
by inverse kinematics just above the wedge of the three-point contact — offset toward the far rim by a random distance
within the chamfer and ``start_lift_mm`` up the hole axis, its press aimed with a random error — and
:class:`leafsystems.alignment.sequencer.AlignmentSequencer` runs the skill: lead-in (push into the wedge, compliant
tilt hold), press (re-aimed from the measured moment), estimate (tilt swept up,
:class:`leafsystems.alignment.estimator.FtMisalignmentEstimator` on a short window), back-off, re-orientation and
re-positioning, feed, hybrid force/velocity insertion.  Success = the sequencer done, the end face ≥ 20 mm below the
true top face along the true axis, and the *filtered* F/T force |f| (``ft.wrench_tcp``, 5 ms low-pass) never above
``alignment.force_limit`` during the compensation and the insertion (the press itself commands 31.6 N).

The calibration presses the known hole at the four tilts of Fig. 2.7, once with the hole leaning toward four world
azimuths (0°, 90°, 180°, −90°: the μ the skill uses) and once all at 0° (a single-azimuth protocol like the
dissertation's): the effective μ depends on the world azimuth of the lean (``summarise``), and the summary compares
both on the same trials.

Writes ``results.json`` (``summary``: ``success_rate``, ``mean_abs_tilt_error_deg``, ``mean_abs_position_error_mm``,
``mu_fitted``, ``mu_true``, ``trials``, ``clearance_mm``, ``time_step_s`` and more), ``trials.json`` (the raw trials,
after every 10), ``tilt.png`` (Fig. 2.8), ``position.png`` (Fig. 2.9), ``closed_form_error.png`` and ``estimators.png``
(planar with the true μ, planar with the calibrated μ, rim3d, on the same trials) and ``replay.html`` (the first
random trial, run in this process while the pool runs the others; the camera on the hole block).  Measured figures:
``docs/results.md`` (Ch. 2); the failures and what was tried: ``docs/notes/alignment.md``.
"""

from dataclasses import dataclass

import numpy as np

from diagrams.alignment_cell import (CALIBRATION_TILTS_DEG, AlignmentCellConfig, AlignmentTrial, alignment_trial,
                                     calibration_fit, peg_hole_geometry, planar_wrenches)
from leafsystems.alignment.contact_model import PegHole, closed_form_error, tilt_error_bound
from leafsystems.alignment.sequencer import FAILURES
from leafsystems.common.io import atomic_write_json
from scenarios._common import ScenarioContext, frame_station, map_trials, save_figure, scenario_main

DESCRIPTION = ("Ch. 2 auto-alignment: μ calibration at four tilts, then random tilted holes: estimate from three-point "
               "contact, compensate, insert 20 mm (Fig. 2.7-2.9).")


@dataclass
class PegAlignmentConfig(AlignmentCellConfig):
    """The alignment cell's configuration (:class:`diagrams.alignment_cell.AlignmentCellConfig`)."""


def _calibrate(cal, g: PegHole, mu0: float):
    """(W (n, 3), α (n,) rad, μ* planar, μ* rim3d) from calibration presses (Eq. 2.34); raises if < 2 usable."""
    W, a, mu = calibration_fit(cal, g, mu0, methods=("exact", "rim3d"))
    return W, a, mu["exact"], mu["rim3d"]


def _offline_errors(trials, g: PegHole, mu: float, method: str, end_face_coeffs=None):
    """Tilt error (deg) and |O_H error| (mm) of one estimator on the trials' recorded windows and TCP poses.

    ``method="end_face"``: :func:`leafsystems.alignment.contact_model.estimate_tilt_end_face` with
    κ = ``end_face_ratio_at(φ̂, end_face_coeffs)``, φ̂ the world azimuth of the estimated x^P (from ψ̂ and the TCP pose
    at the latch).
    """
    from pydrake.math import RigidTransform, RotationMatrix

    from leafsystems.alignment.motions import hole_in_world
    from leafsystems.alignment.contact_model import (end_face_ratio_at, estimate_tilt_end_face, misalignment_from_tcp_wrench,
                                           planar_wrench_from_tcp)

    tilt_err, pos_err = [], []
    for tr in trials:
        w = np.asarray(tr["window_wrench"], float)
        # a trial that failed before the latch has no window (and misalignment_from_tcp_wrench raises on NaN ψ)
        valid = np.all(np.isfinite(w))
        R_WT = np.asarray(tr["R_WT_latch"]).reshape(3, 3)
        if valid and method == "end_face":
            Fx, Fz, My, psi, _, valid = planar_wrench_from_tcp(w)
            x_P = R_WT @ [np.cos(psi), np.sin(psi), 0.0]
            kappa = end_face_ratio_at(np.arctan2(x_P[1], x_P[0]), end_face_coeffs)
            alpha, ok = estimate_tilt_end_face(Fx, Fz, My, g, mu, kappa)
            valid = bool(valid and ok)
        elif valid:
            alpha, psi, _, valid = misalignment_from_tcp_wrench(w, g, mu, method)
        if not valid:
            tilt_err.append(np.nan)
            pos_err.append(np.nan)
            continue
        X_WT = RigidTransform(RotationMatrix(R_WT), tr["p_WT_latch"])
        p_WH, _ = hole_in_world(X_WT, float(alpha), float(psi), g)
        tilt_err.append(np.degrees(alpha) - tr["alpha_true_deg"])
        pos_err.append(1e3 * np.linalg.norm(p_WH - np.asarray(tr["p_WH_true"])))
    return np.array(tilt_err), np.array(pos_err)


def _lateral_error_mm(tr) -> float:
    """Error of the estimated O_H across the true hole axis (the dissertation's L_PH error, Fig. 2.9), mm."""
    d = np.asarray(tr["p_WH_hat"]) - np.asarray(tr["p_WH_true"])
    z = np.asarray(tr["z_WH_true"])
    return float(1e3 * np.linalg.norm(d - (d @ z) * z))


def run(config: PegAlignmentConfig, ctx: ScenarioContext) -> dict:
    g = peg_hole_geometry(config.station)
    # 1. Calibration (Fig. 2.7): the known hole at the four tilts, the wrench of the slipping press recorded; once at
    # the configured azimuths (the skill's μ) and once all at azimuth 0° (the single-azimuth protocol, for comparison).
    tilts = CALIBRATION_TILTS_DEG if not ctx.quick else CALIBRATION_TILTS_DEG[::3]  # --quick: 10.36° and 26.47°
    azimuths = config.calibration_azimuths_deg if not ctx.quick else config.calibration_azimuths_deg[::3]
    if len(config.calibration_azimuths_deg) != len(CALIBRATION_TILTS_DEG):
        raise ValueError(f"calibration_azimuths_deg needs one azimuth per calibration tilt "
                         f"({len(CALIBRATION_TILTS_DEG)}), got {config.calibration_azimuths_deg}")
    sets = {"spread": azimuths, "az0": [0.0] * len(tilts)}
    cal_specs = [AlignmentTrial(k, 10_000 + ctx.seed * 100 + k, config, config.mu0, tilt_deg=a, azimuth_deg=az,
                           calibration=True) for name, azs in sets.items() for k, (a, az) in enumerate(zip(tilts, azs))]
    cal_all = map_trials(alignment_trial, cal_specs, jobs=ctx.jobs, desc="calibration")
    cal, cal_az0 = cal_all[:len(tilts)], cal_all[len(tilts):]
    fits = {name: _calibrate(c, g, config.mu0) for name, c in (("spread", cal), ("az0", cal_az0))}
    W_cal, a_cal, mu_fit, mu_fit_rim3d = fits["spread"]
    mu_fit_az0 = fits["az0"][2]

    # 2. Trials on random holes, the skill's estimator with the calibrated μ; the raw trials are saved after each
    # chunk (trials.json), so a long run that is stopped keeps what it has (trial k's seed does not depend on n).
    # Trial 0 is recorded (replay.html): it runs here with the Meshcat, its seed fixes its outcome all the same.
    n = ctx.trials_or(25, 2)
    specs = [AlignmentTrial(k, ctx.seed * 1_000_003 + k, config, mu_fit) for k in range(n)]
    meshcat = ctx.recording_meshcat()
    frame_station(meshcat, config.station, above=0.05)
    trials = []
    for start in range(0, n, 10):
        trials += map_trials(alignment_trial, specs[start:start + 10], jobs=ctx.jobs, desc=f"trials {start + 1}-",
                             first_meshcat=meshcat if start == 0 else None)
        atomic_write_json(ctx.out_dir / "trials.json", {"mu_fitted": mu_fit, "mu_fitted_rim3d": mu_fit_rim3d,
                                                        "mu_fitted_az0": mu_fit_az0, "calibration": cal,
                                                        "calibration_az0": cal_az0, "trials": trials})
    return summarise(config, cal + cal_az0, W_cal, a_cal, mu_fit, mu_fit_rim3d, mu_fit_az0, trials, ctx)


def summarise_saved(trials_json, out_dir, config: PegAlignmentConfig | None = None) -> dict:
    """:func:`summarise` from a run's ``trials.json`` (written after every 10 trials), e.g. of a stopped long run.

    ``config`` must be the run's (default: the dataclass defaults); figures go to ``out_dir``.  Returns the same
    dict as :func:`run`, e.g. ``summarise_saved("out/peg_alignment/trials.json", "out/partial")["summary"]``.
    """
    from pathlib import Path

    from leafsystems.common.io import read_json

    config = config if config is not None else PegAlignmentConfig()
    saved = read_json(trials_json, null_as_nan=True)
    g = peg_hole_geometry(config.station)
    W_cal, a_cal, mu_fit, mu_fit_rim3d = _calibrate(saved["calibration"], g, config.mu0)
    mu_fit_az0 = _calibrate(saved["calibration_az0"], g, config.mu0)[2]
    ctx = ScenarioContext(name="peg_alignment", out_dir=Path(out_dir))
    ctx.out_dir.mkdir(parents=True, exist_ok=True)
    return summarise(config, saved["calibration"] + saved["calibration_az0"], W_cal, a_cal, mu_fit, mu_fit_rim3d,
                     mu_fit_az0, saved["trials"], ctx)


def summarise(config: PegAlignmentConfig, cal, W_cal, a_cal, mu_fit, mu_fit_rim3d, mu_fit_az0, trials, ctx) -> dict:
    """The summary, estimator comparison and figures from the calibration and the trials' raw results."""
    g = peg_hole_geometry(config.station)
    mu_true = float(config.station.mu)
    n = len(trials)

    success = np.array([t["success"] for t in trials])
    estimated = np.array([np.isfinite(t["alpha_hat_deg"]) for t in trials])
    tilt_err = np.array([t["alpha_hat_deg"] - t["alpha_true_deg"] for t in trials])
    pos_err = np.array([1e3 * np.linalg.norm(np.subtract(t["p_WH_hat"], t["p_WH_true"])) for t in trials])
    lat_err = np.array([_lateral_error_mm(t) for t in trials])
    compare = {}
    for name, mu, method in (("planar_true_mu", mu_true, "exact"), ("planar_calibrated", mu_fit, "exact"),
                             ("planar_calibrated_az0", mu_fit_az0, "exact"),
                             ("closed_form_calibrated", mu_fit, "closed_form"), ("rim3d_true_mu", mu_true, "rim3d"),
                             ("rim3d_calibrated", mu_fit_rim3d, "rim3d")):
        te, pe = _offline_errors(trials, g, mu, method)
        compare[name] = _comparison(mu, te, pe)
    # the correction: κ(φ) = k0 + k2 cos 2φ fitted on all calibration presses (at the planar μ*), then α̂ with it
    from leafsystems.alignment.contact_model import fit_end_face_ratio

    cal_ok = [c for c in cal if c["final_phase"] == "done" and np.all(np.isfinite(c["window_wrench"]))]
    phi_cal = np.radians([c["azimuth_deg"] for c in cal_ok])
    if np.unique(np.round(np.cos(2 * phi_cal), 6)).size >= 2:
        end_face_coeffs = fit_end_face_ratio(planar_wrenches([c["window_wrench"] for c in cal_ok]),
                                             np.radians([c["alpha_true_deg"] for c in cal_ok]), phi_cal, g, mu_fit)
        te, pe = _offline_errors(trials, g, mu_fit, "end_face", end_face_coeffs)
    else:  # the presses that succeeded do not determine the cos 2φ term
        end_face_coeffs, te, pe = np.full(2, np.nan), np.full(len(trials), np.nan), np.full(len(trials), np.nan)
    compare["end_face_calibrated"] = {**_comparison(mu_fit, te, pe), "end_face_coeffs": end_face_coeffs.tolist()}
    # the cause of the azimuth-dependent bias: the end-face forces' lateral share κ (planar model: κ = μ)
    from leafsystems.alignment.contact_model import end_face_force_ratio

    latched = [t for t in trials if np.all(np.isfinite(t["window_wrench"]))]
    kappa = (end_face_force_ratio(*planar_wrenches([t["window_wrench"] for t in latched]).T,
                                  np.radians([t["alpha_true_deg"] for t in latched]), g, mu_true)
             if latched else np.array([]))
    az_latched = np.array([t["azimuth_deg"] for t in latched])
    near_plane = np.abs(np.sin(np.radians(az_latched))) < 0.5  # lean within ±30° of the arm's x–z plane
    penetration = max(t["max_penetration_mm"] for t in cal + trials)
    summary = {
        "success_rate": float(success.mean()),
        "mean_abs_tilt_error_deg": _nanmean(np.abs(tilt_err[estimated])),
        "mean_abs_position_error_mm": _nanmean(pos_err[estimated]),
        "mean_abs_lateral_position_error_mm": _nanmean(lat_err[estimated]),
        "mu_fitted": mu_fit,
        "mu_true": mu_true,
        "mu_fitted_rim3d": mu_fit_rim3d,
        "mu_fitted_az0": mu_fit_az0,
        "calibration_azimuths_deg": list(config.calibration_azimuths_deg),
        "trials": n,
        "successes": int(success.sum()),
        "estimates": int(estimated.sum()),
        "clearance_mm": config.station.hole.clearance_mm,
        "chamfer_mm": config.station.hole.chamfer_mm,
        "time_step_s": config.station.time_step,
        "force_limit_N": config.alignment.force_limit,
        "max_filtered_force_after_press_N": max(t["peak_force_after_press_N"] for t in trials),
        "max_penetration_mm": penetration,
        "mean_abs_tilt_error_true_mu_deg": compare["planar_true_mu"]["mean_abs_tilt_error_deg"],
        "mean_abs_tilt_error_rim3d_deg": compare["rim3d_calibrated"]["mean_abs_tilt_error_deg"],
        "mean_abs_tilt_error_calibrated_az0_deg": compare["planar_calibrated_az0"]["mean_abs_tilt_error_deg"],
        "mean_abs_tilt_error_end_face_deg": compare["end_face_calibrated"]["mean_abs_tilt_error_deg"],
        "mean_abs_position_error_end_face_mm": compare["end_face_calibrated"]["mean_abs_position_error_mm"],
        "end_face_coeffs": compare["end_face_calibrated"]["end_face_coeffs"],
        "median_end_face_ratio_near_arm_plane": _nanmedian(kappa[near_plane]),
        "median_end_face_ratio_off_arm_plane": _nanmedian(kappa[~near_plane]),
        "failures": {f: int(sum(t["failure"] == f for t in trials)) for f in FAILURES if f != "none"},
        "mean_trial_sim_time_s": float(np.mean([t["sim_time_s"] for t in trials])),
    }
    _plot_tilt(trials, g, ctx)
    _plot_position(trials, lat_err, pos_err, g, ctx)
    _plot_estimators(trials, compare, kappa, az_latched, mu_true, ctx)
    save_figure(plot_closed_form_error(g, [0.0, mu_fit, mu_true, 0.3]), ctx, "closed_form_error.png")
    return {"summary": summary, "calibration": {"trials": cal, "wrenches": W_cal.tolist(),
                                                "alphas_deg": np.degrees(a_cal).tolist()},
            "estimators": compare, "end_face_ratio": kappa.tolist(), "trials": trials}


def _comparison(mu, tilt_err, pos_err) -> dict:
    return {"mu": mu, "valid": int(np.isfinite(tilt_err).sum()), "mean_abs_tilt_error_deg": _nanmean(np.abs(tilt_err)),
            "mean_tilt_error_deg": _nanmean(tilt_err), "mean_abs_position_error_mm": _nanmean(pos_err),
            "tilt_error_deg": tilt_err.tolist()}


def _nanmedian(x) -> float:
    x = np.asarray(x, float)
    return float(np.nanmedian(x)) if np.isfinite(x).any() else float("nan")


def _nanmean(x) -> float:
    x = np.asarray(x, float)
    return float(np.nanmean(x)) if np.isfinite(x).any() else float("nan")


def _plot_tilt(trials, g: PegHole, ctx) -> None:
    """Fig. 2.8: estimated vs actual tilt with the ±acos(r/R) band."""
    import matplotlib.pyplot as plt

    a = np.array([t["alpha_true_deg"] for t in trials])
    ah = np.array([t["alpha_hat_deg"] for t in trials])
    ok = np.array([t["success"] for t in trials])
    band = np.degrees(g.alpha_min)
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    lim = np.array([0.0, 35.0])
    ax.fill_between(lim, lim - band, lim + band, color="0.9", label=f"±acos(r/R) = ±{band:.2f}° (Eq. 2.5)")
    ax.plot(lim, lim, "k-", lw=0.8)
    ax.plot(a[ok], ah[ok], "o", label="inserted")
    ax.plot(a[~ok], ah[~ok], "rx", label="failed")
    ax.set_xlabel("actual tilt α (deg)")
    ax.set_ylabel("estimated tilt α̂ (deg)")
    ax.set_title(f"Tilt estimates over {len(trials)} trials (planar model, calibrated μ)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    save_figure(fig, ctx, "tilt.png")


def _plot_position(trials, lat_err, pos_err, g: PegHole, ctx) -> None:
    """Fig. 2.9: position error of O_H per trial with the ±w band (Eq. 2.4)."""
    import matplotlib.pyplot as plt

    k = np.arange(1, len(trials) + 1)
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    w = 1e3 * g.chamfer
    ax.axhspan(0, w, color="0.92", label=f"w = {w:g} mm (Eq. 2.4)")
    ax.plot(k, lat_err, "o", label="across the hole axis (L_PH)")
    ax.plot(k, pos_err, "s", mfc="none", label="3-D |O_H error|")
    ax.set_yscale("log")
    ax.set_xlabel("trial")
    ax.set_ylabel("position error (mm)")
    ax.set_title("Hole-centre estimate error per trial")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, which="both")
    save_figure(fig, ctx, "position.png")


def _plot_estimators(trials, compare, kappa, az_kappa, mu, ctx) -> None:
    """Tilt error of each estimator on the same trials' recorded wrenches, over the tilt and the hole azimuth; and
    the end-face force ratio κ (``contact_model.end_face_force_ratio``) over the azimuth."""
    import matplotlib.pyplot as plt

    a = np.array([t["alpha_true_deg"] for t in trials])
    az = np.array([t["azimuth_deg"] for t in trials])
    fig, axes = plt.subplots(1, 3, figsize=(15.0, 4.4))
    axes[2].plot(az_kappa, kappa, "ko", mfc="none")
    axes[2].axhline(mu, color="C0", label=f"planar model: κ = μ = {mu:g}")
    axes[2].set_ylim(0.0, 1.0)
    axes[2].set_xlabel("hole azimuth (deg, world)")
    axes[2].set_ylabel("end-face lateral/axial force ratio κ at the true tilt")
    axes[2].legend(fontsize=7)
    axes[2].grid(alpha=0.3)
    axes = axes[:2]
    for name, marker in (("planar_true_mu", "o"), ("planar_calibrated", "s"), ("planar_calibrated_az0", "D"),
                         ("rim3d_true_mu", "^"), ("rim3d_calibrated", "v"), ("end_face_calibrated", "*")):
        c = compare[name]
        label = f"{name} (μ = {c['mu']:.3f}): mean |err| {c['mean_abs_tilt_error_deg']:.2f}°"
        for ax, x in zip(axes, (a, az)):
            ax.plot(x, c["tilt_error_deg"], marker, mfc="none", label=label)
    for ax, xlabel in zip(axes, ("actual tilt α (deg)", "hole azimuth (deg, world)")):
        ax.axhline(0, color="k", lw=0.8)
        ax.set_xlabel(xlabel)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("α̂ − α (deg)")
    axes[0].legend(fontsize=7)
    fig.suptitle("Estimators on the same trials' recorded wrenches (calibrated: 4 azimuths; _az0: all at 0°)")
    save_figure(fig, ctx, "estimators.png")


def main(argv=None):
    return scenario_main("peg_alignment", PegAlignmentConfig, run, DESCRIPTION, argv)


def plot_closed_form_error(g: PegHole, mu, F_x: float = 30.0, F_z: float = 10.0, alpha_max_deg: float = 40.0,
                           n: int = 400):
    """Figure of α̂ − α over α for Eq. (2.29) and the exact root, one curve per μ; returns the matplotlib Figure.

    ``mu`` is a float or a sequence of them.
    The tilt axis starts 0.05° above acos(r/R).
    """
    import matplotlib.pyplot as plt

    alpha = np.linspace(g.alpha_min + np.radians(0.05), np.radians(alpha_max_deg), n)
    deg = np.degrees
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    worst_exact = np.zeros_like(alpha)
    for m in np.atleast_1d(np.asarray(mu, dtype=float)):
        err_exact, err_closed = closed_form_error(alpha, g, m, F_x, F_z)
        worst_exact = np.fmax(worst_exact, np.abs(err_exact))
        ax.plot(deg(alpha), deg(err_closed), label=f"closed form (2.29), μ = {m:g}")
    ax.plot(deg(alpha), deg(worst_exact), "k--", label="exact root of (2.28), max |error| over μ")
    band = deg(tilt_error_bound(g))
    ax.axhspan(-band, band, color="0.92", zorder=0, label=f"±acos(r/R) = ±{band:.3f}°")
    ax.axvline(deg(g.alpha_min), color="0.5", lw=0.8)
    ax.set_xlabel("true tilt α (deg)")
    ax.set_ylabel("α̂ − α (deg)")
    ax.set_title(f"R − r = {1e6 * g.clearance:.1f} µm, F_x = {F_x:g} N, F_z = {F_z:g} N (noiseless)")
    ax.legend(fontsize=8)
    ax.grid(True, alpha=0.3)
    return fig


if __name__ == "__main__":
    main()
