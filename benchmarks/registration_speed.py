"""Registration speed: SPR (leafsystems.registration.spr) against pycpd in the same run, one BLAS thread.

Regimes (the issue's targets in brackets)::

    tracking  N = 50 nodes on a 1 m 3-D curve, M = 200 cloud points, <= 30 iterations with the convergence test
              [median <= 2 ms and <= 0.5x pycpd; <= 120 us per iteration with 30 iterations forced]; SPR stops by
              pycpd's test (|Δσ²| <= 1e-3, SprParams.converge = "sigma2"); its default relative-Q test is reported
              beside ("spr_relative_q_test_*": stricter, more iterations; docs/notes/registration.md)
    grasp     N = M = 900 3-D surface points, lambda = 50 (Sec. 5.4), <= 30 iterations
              [median <= 150 ms and <= 0.1x pycpd, error no worse than CPD's]
    scaling   N = M in {50, 200, 1000, 5000}: a full registration (time, peak memory), and one E-step (dense vs
              truncated) and one M-step (dense vs low-rank) at its final sigma^2
    chui      the Chui–Rangarajan sets (~100 points, 2-D; --chui-dir, one sample per file of every kind and level,
              --chui-samples more): SprParams() against pycpd at pycpd's defaults, each set normalised (Sec. 4.5)
              [median time ratio <= 1 at equal or better mean error]
    defaults  the tracking problem above and a small one ("bend": a 1 cm bend plus a 5 mm shift, 3 mm noise) with
              SprParams() against the tracking pycpd (lambda = 3, 30 iterations, |Δσ²| <= 1e-3)
              [time ratio <= 0.5, error no worse than pycpd's, on each]

Run:  python -m benchmarks.registration_speed [--repeats R] [--only tracking,grasp,scaling,chui,defaults]
      [--chui-dir DIR] [--out FILE.json]

Each problem is timed as the best of k runs (tracking k = 3, grasp k = 2, the same k for SPR and pycpd), so other
jobs on the shared machine inflate the figures less; medians are over the problems.  Prints each regime's figures as
JSON (``--out FILE.json`` writes them); the measured figures are in ``docs/results.md``.
"""
from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")  # before numpy: single BLAS thread for both libraries
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import time  # noqa: E402
import tracemalloc  # noqa: E402

import numpy as np  # noqa: E402
from pycpd import DeformableRegistration  # noqa: E402
from threadpoolctl import threadpool_limits  # noqa: E402

from leafsystems.registration import shapes  # noqa: E402
from leafsystems.registration.params import SprParams
from leafsystems.registration.spr import register

# The EM alone (one pass, like pycpd): robust_normalize's second pass is an accuracy option, not part of the timing.
# Tracking compares like with like: SPR stops by pycpd's own test, |Δσ²| <= tol in normalised units
# (SprParams.converge = "sigma2"), at pycpd's tol and iteration cap; beside it, SPR's default test (relative change
# of Q̃ <= tol), which runs more iterations than pycpd's (docs/notes/registration.md, "Convergence tests").
TRACKING = SprParams(max_iter=30, tol=1e-3, robust_normalize=False, converge="sigma2")
TRACKING_Q = SprParams(max_iter=30, tol=1e-3, robust_normalize=False, converge="q")
GRASP = SprParams(lam=50.0, max_iter=30, tol=1e-4, robust_normalize=False, converge="q")


def tracking_problem(rng: np.random.Generator):
    """Previous estimate X (50 nodes of a 1 m curve) and a new cloud Y (200 noisy points of the moved curve)."""
    curve = shapes.curve3d(rng, 50, 1.0)
    moved = shapes.deform(curve, rng, 0.15, width=0.3) + rng.normal(scale=0.01, size=3)
    s = np.linspace(0, 49, 200)
    Y = np.stack([np.interp(s, np.arange(50), moved[:, d]) for d in range(3)], axis=1)
    return curve, Y + rng.normal(scale=0.003, size=Y.shape), moved


def grasp_problem(rng: np.random.Generator, n: int = 900):
    """A 3-D object surface (a bumpy ellipsoid, n points) and a deformed, resampled, noisy copy of n points."""
    def surface(m, seed):
        r = np.random.default_rng(seed)
        u = r.normal(size=(m, 3))
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        bump = 1 + 0.15 * np.sin(3 * u[:, 0]) * np.cos(2 * u[:, 1])
        return u * bump[:, None] * [0.08, 0.05, 0.03]

    X = surface(n, rng.integers(1 << 30))
    base = surface(n, rng.integers(1 << 30))
    Y = shapes.deform(base / 0.06, rng, 1.0) * 0.06 + rng.normal(scale=5e-4, size=base.shape)
    return X, Y


def cpd(X, Y, lam, max_iter, tol, normalize=True):
    """pycpd with each set normalised by its own statistics (Sec. 4.5; SPR's default frame uses the source's for
    both, which changes no cost); returns (T(X), iterations)."""
    def norm(A):
        m = A.mean(0)
        s = np.sqrt(((A - m) ** 2).sum(1).mean())
        return (A - m) / s, m, s

    Xn, _, _ = norm(X) if normalize else (X, 0, 1)
    Yn, my, sy = norm(Y) if normalize else (Y, 0, 1)
    reg = DeformableRegistration(X=Yn, Y=Xn, alpha=lam, beta=2.0, w=0.1, max_iterations=max_iter, tolerance=tol)
    TX, _ = reg.register()
    return TX * sy + my, reg.iteration


def _best(fn, k: int):
    """(min wall time over k runs, last result): the least-disturbed run on a machine shared with other jobs.
    Every method gets the same k, so the ratio stays fair."""
    best, out = math.inf, None
    for _ in range(k):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def bench_tracking(repeats: int, k: int = 3) -> dict:
    rng = np.random.default_rng(0)
    problems = [tracking_problem(rng) for _ in range(repeats)]
    register(*problems[0][:2], TRACKING)  # warm-up (imports, caches)
    rows = {"spr": [], "spr_q": [], "forced": [], "cpd": []}
    forced = SprParams(max_iter=30, tol=1e-300, robust_normalize=False)
    for X, Y, truth in problems:
        for name, fn in (("spr", lambda: register(X, Y, TRACKING)), ("spr_q", lambda: register(X, Y, TRACKING_Q)),
                         ("forced", lambda: register(X, Y, forced)), ("cpd", lambda: cpd(X, Y, 3.0, 30, 1e-3))):
            t, out = _best(fn, k)
            if name == "cpd":
                TX, it = out
            else:
                TX, it = out.X_warped, out.iterations
            rows[name].append((t, it, np.linalg.norm(TX - truth, axis=1).mean()))
    med = {n: float(np.median([r[0] for r in v])) for n, v in rows.items()}
    its = {n: float(np.median([r[1] for r in v])) for n, v in rows.items()}
    err = {n: 1e3 * float(np.mean([r[2] for r in v])) for n, v in rows.items()}
    per_it = float(np.median([r[0] / r[1] for r in rows["forced"]]))
    return {
        "spr_median_ms": 1e3 * med["spr"], "pycpd_median_ms": 1e3 * med["cpd"], "ratio": med["spr"] / med["cpd"],
        "spr_iterations_median": its["spr"], "pycpd_iterations_median": its["cpd"],
        "spr_forced30_us_per_iteration_median": 1e6 * per_it,
        "spr_error_mm": err["spr"], "pycpd_error_mm": err["cpd"],
        "spr_relative_q_test_median_ms": 1e3 * med["spr_q"], "spr_relative_q_test_ratio": med["spr_q"] / med["cpd"],
        "spr_relative_q_test_iterations_median": its["spr_q"], "spr_relative_q_test_error_mm": err["spr_q"],
        "target_median_met": bool(med["spr"] <= 2e-3 and med["spr"] <= 0.5 * med["cpd"]),
        "target_per_iteration_met": bool(per_it <= 120e-6),
    }


def bench_grasp(repeats: int, k: int = 2) -> dict:
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(1)
    problems = [grasp_problem(rng) for _ in range(repeats)]
    t_spr, t_cpd, e_spr, e_cpd, it_spr = [], [], [], [], []
    for X, Y in problems:
        t, res = _best(lambda: register(X, Y, GRASP), k)
        t_spr.append(t)
        it_spr.append(res.iterations)
        t, (TX, _) = _best(lambda: cpd(X, Y, 50.0, 30, 1e-3), k)
        t_cpd.append(t)
        # error: mean distance of T(X) to the nearest target point (no ground-truth correspondence exists)
        tree = cKDTree(Y)
        e_spr.append(tree.query(res.X_warped)[0].mean())
        e_cpd.append(tree.query(TX)[0].mean())
    med_spr, med_cpd = float(np.median(t_spr)), float(np.median(t_cpd))
    return {
        "spr_median_ms": 1e3 * med_spr, "pycpd_median_ms": 1e3 * med_cpd, "ratio": med_spr / med_cpd,
        "spr_iterations_median": float(np.median(it_spr)),
        "spr_error_mm": 1e3 * float(np.mean(e_spr)), "pycpd_error_mm": 1e3 * float(np.mean(e_cpd)),
        "target_met": bool(med_spr <= 0.150 and med_spr <= 0.1 * med_cpd and np.mean(e_spr) <= np.mean(e_cpd)),
    }


def bend_problem(rng: np.random.Generator):
    """The small tracking step: 50 nodes of a 1 m 3-D curve, the curve bent by 1 cm (a smooth bump across its
    middle) and shifted by 5 mm, 200 points along it with 3 mm noise."""
    curve = shapes.curve3d(rng, 50, 1.0)
    u = np.linspace(-1.0, 1.0, 50)
    normal = rng.normal(size=3)
    normal /= np.linalg.norm(normal)
    shift = rng.normal(size=3)
    moved = curve + 0.01 * np.exp(-4.0 * u**2)[:, None] * normal + 0.005 * shift / np.linalg.norm(shift)
    s = np.linspace(0, 49, 200)
    Y = np.stack([np.interp(s, np.arange(50), moved[:, d]) for d in range(3)], axis=1)
    return curve, Y + rng.normal(scale=0.003, size=Y.shape), moved


def bench_defaults(repeats: int, k: int = 3) -> dict:
    """SprParams() against the tracking pycpd on the tracking problem and the small bend, per registration."""
    out = {}
    for name, make, seed in (("tracking", tracking_problem, 0), ("bend", bend_problem, 3)):
        rng = np.random.default_rng(seed)
        problems = [make(rng) for _ in range(repeats)]
        register(*problems[0][:2])  # warm-up
        t_spr, t_cpd, e_spr, e_cpd, it_spr, it_cpd = [], [], [], [], [], []
        for X, Y, truth in problems:
            t, res = _best(lambda: register(X, Y), k)
            t_spr.append(t)
            it_spr.append(res.iterations)
            e_spr.append(np.linalg.norm(res.X_warped - truth, axis=1).mean())
            t, (TX, it) = _best(lambda: cpd(X, Y, 3.0, 30, 1e-3), k)
            t_cpd.append(t)
            it_cpd.append(it)
            e_cpd.append(np.linalg.norm(TX - truth, axis=1).mean())
        med_spr, med_cpd = float(np.median(t_spr)), float(np.median(t_cpd))
        out[name] = {
            "spr_median_ms": 1e3 * med_spr, "pycpd_median_ms": 1e3 * med_cpd, "ratio": med_spr / med_cpd,
            "spr_iterations_median": float(np.median(it_spr)), "pycpd_iterations_median": float(np.median(it_cpd)),
            "spr_error_mm": 1e3 * float(np.mean(e_spr)), "pycpd_error_mm": 1e3 * float(np.mean(e_cpd)),
            "target_met": bool(med_spr <= 0.5 * med_cpd and np.mean(e_spr) <= np.mean(e_cpd)),
        }
    return out


def bench_chui(chui_dir: str, samples: int = 1, k: int = 2) -> dict:
    """SprParams() against pycpd at its defaults on the CHUI sets (all shapes, kinds and levels, ``samples`` per file):
    per-registration times (best of k) and the data README's error over the rows with ground truth."""
    from leafsystems.registration import chui
    from leafsystems.registration.peers import pycpd_register

    t_spr, t_cpd, e_spr, e_cpd = [], [], [], []
    for shape in chui.SHAPES:
        for kind in chui.KINDS:
            for lv in chui.LEVELS[kind]:
                for s in chui.load_chui(chui_dir, shape, kind, lv, samples):
                    t, res = _best(lambda: register(s.x, s.y), k)
                    t_spr.append(t)
                    e_spr.append(np.linalg.norm(res.X_warped[s.rows] - s.truth, axis=1).mean())
                    t, TX = _best(lambda: pycpd_register(s.x, s.y), k)
                    t_cpd.append(t)
                    e_cpd.append(np.linalg.norm(TX[s.rows] - s.truth, axis=1).mean())
    ratios = np.array(t_spr) / np.array(t_cpd)
    med_spr, med_cpd = float(np.median(t_spr)), float(np.median(t_cpd))
    return {
        "registrations": len(t_spr), "spr_median_ms": 1e3 * med_spr, "pycpd_median_ms": 1e3 * med_cpd,
        "ratio_of_medians": med_spr / med_cpd, "median_ratio": float(np.median(ratios)),
        "spr_mean_ms": 1e3 * float(np.mean(t_spr)), "pycpd_mean_ms": 1e3 * float(np.mean(t_cpd)),
        "spr_error": float(np.mean(e_spr)), "pycpd_error": float(np.mean(e_cpd)),
        "target_met": bool(med_spr <= med_cpd and np.mean(e_spr) <= np.mean(e_cpd)),
    }


def bench_scaling(sizes=(50, 200, 1000, 5000)) -> list:
    """Per size N = M: a full registration (<= 60 iterations: total time, peak memory, which paths ran), and the
    cost of one E-step (dense vs KD-tree truncated) and one M-step (dense LU vs low-rank Woodbury) at its final σ²."""
    from leafsystems.registration import estep, kernel, local_structure, mstep

    rows = []
    rng = np.random.default_rng(2)
    for n in sizes:
        X, Y = grasp_problem(rng, n)
        params = SprParams(max_iter=60, tol=1e-5, robust_normalize=False, converge="q")
        tracemalloc.start()
        t0 = time.perf_counter()
        res = register(X, Y, params)
        dt = time.perf_counter() - t0
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        Xn, Yn = res.X_norm, res.to_normalized_target(Y)
        Xw = res.to_normalized_target(res.X_warped)
        s2 = res.sigma2 / res.y_scale**2
        c = estep._outlier_constant(s2, 0.1, n, 1.0 / n, 3)
        yy = np.einsum("ij,ij->i", Yn, Yn)
        t_dense = _best(lambda: estep._estep_dense(Xw, Yn, yy, s2, c, n * n >= estep._SINGLE_MIN), 3)[0]
        t_tr, E = _best(lambda: estep._estep_truncated(Xw, Yn, s2, c), 3)
        row = {"N": n, "M": n, "iterations": res.iterations, "register_ms": 1e3 * dt,
               "register_ms_per_iteration": 1e3 * dt / res.iterations, "peak_MB": peak / 2**20,
               "final_P_sparse": not isinstance(res.P, np.ndarray),
               "estep_dense_ms": 1e3 * t_dense, "estep_truncated_ms": 1e3 * t_tr if E is not None else None}
        Ed = estep._estep_dense(Xw, Yn, yy, s2, c)
        R = Ed.PY - Ed.P1[:, None] * Xn
        Phi = local_structure.local_structure_matrix(Xn, 5)
        t0 = time.perf_counter()
        eig = kernel.kernel_eigs(Xn, 2.0)
        row["lowrank_setup_ms"] = 1e3 * (time.perf_counter() - t0)
        if eig is not None:
            U, lam = eig
            PhiU = Phi @ U
            row["rank"] = int(len(lam))
            row["mstep_lowrank_ms"] = 1e3 * _best(
                lambda: mstep.mstep_lowrank(U, lam, PhiU, Ed.P1, R, 3.0, 100.0, s2), 3)[0]
        if n <= 2000:
            G = kernel.gaussian_kernel(Xn, Xn, 2.0)
            C = 100.0 * (Phi @ G) + 3.0 * np.eye(n)
            row["mstep_dense_ms"] = 1e3 * _best(lambda: mstep.mstep_dense(G, C, Ed.P1, R, s2), 3)[0]
        rows.append(row)
    return rows


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(prog="python -m benchmarks.registration_speed", description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=30)
    p.add_argument("--only", default="tracking,grasp,scaling,chui,defaults")
    p.add_argument("--out", default=None)
    p.add_argument("--chui-dir", default="/work/shared/data/chui")
    p.add_argument("--chui-samples", type=int, default=1)
    args = p.parse_args(argv)
    out = {}
    with threadpool_limits(1):
        which = args.only.split(",")
        if "tracking" in which:
            out["tracking"] = bench_tracking(args.repeats)
            print("tracking:", json.dumps(out["tracking"], indent=1), flush=True)
        if "grasp" in which:
            out["grasp"] = bench_grasp(max(3, args.repeats // 4))
            print("grasp:", json.dumps(out["grasp"], indent=1), flush=True)
        if "defaults" in which:
            out["defaults"] = bench_defaults(args.repeats)
            print("defaults:", json.dumps(out["defaults"], indent=1), flush=True)
        if "chui" in which:
            out["chui"] = bench_chui(args.chui_dir, args.chui_samples)
            print("chui:", json.dumps(out["chui"], indent=1), flush=True)
        if "scaling" in which:
            out["scaling"] = bench_scaling()
            cols = ["N", "iterations", "register_ms", "register_ms_per_iteration", "peak_MB", "final_P_sparse",
                    "estep_dense_ms", "estep_truncated_ms", "rank", "lowrank_setup_ms", "mstep_lowrank_ms",
                    "mstep_dense_ms"]
            print(" | ".join(cols))
            for r in out["scaling"]:
                print(" | ".join(f"{r.get(k):.2f}" if isinstance(r.get(k), float) else str(r.get(k)) for k in cols))
    if args.out:
        with open(args.out, "w") as f:
            json.dump(out, f, indent=2)
    return out


if __name__ == "__main__":
    main()
