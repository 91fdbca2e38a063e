"""What the stability certificate costs in prediction error: ``python -m benchmarks.gmr_stable_fit [--data FILE]``.

Four fits of the same data, scored on held-out demonstrations: the plain GMR of Sec. 3.3 (:func:`fit_gmr`), and the
stable-by-construction fits (:func:`fit_stable_gmr`) under the printed condition 3.16, under the weaker
dissipation condition of the corrected proof (both with zero preloads, 3.15), and under dissipation plus the
sampled-data small-gain ball of the station's loop (``--servo`` stiffness, T = 1 ms, d = 2, τ_s = 5 ms).  Each model
is then run through :func:`lyapunov_check` on the 6-D embedding with the Sec. 3.4 feed and that sampled loop.

``--data`` takes an ``.npz`` with ``W`` (n, 6) [τ; f] wrenches on the peg (N·m, N), ``V`` (n, 4)
[v_x, v_y, ω_x, ω_y] (m/s, rad/s) and ``episode`` (n,) demonstration ids; the last ``--heldout`` episodes are held
out.  Without it, seeded synthetic demonstrations stand in (:func:`synthetic_demonstrations`: a phase-aware strategy
with a counter-rotating phase and a preload, each demonstration with its own ±20 % gain and noise).
The gains are illustrative (Theorem 1's inner loop and a damped environment), set with ``--kp``/``--kd``.
"""
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from leafsystems.admittance.gmr import fit_gmr
from leafsystems.admittance.stable_fit import fit_stable_gmr
from leafsystems.admittance.stability import lyapunov_check


def synthetic_demonstrations(rng, n_demos: int = 50, per_demo: int = 300):
    """Two contact phases told apart by the axial force, as a phase-aware demonstrator needs them
    (:mod:`leafsystems.admittance.expert`, ``docs/drake_facts.md``).

    Chamfer contact (f_z > −4 N): the peg is turned *against* the measured moment (ω = −0.03 τ, rad/s per N·m —
    a rotation with the moment turns it the wrong way there) and moved laterally with 2 mm/s per N; bore-mouth contact
    (f_z ≤ −4 N): ω = +0.05 τ, 0.5 mm/s per N, and a lateral drift of 0.5 mm/s along +x (a preload).
    """
    W, V, ep = [], [], []
    for k in range(n_demos):
        g = rng.uniform(0.8, 1.2)
        w = rng.normal(size=(per_demo, 6)) * np.r_[0.05, 0.05, 0.005, 2.0, 2.0, 3.0] + np.r_[0, 0, 0, 0, 0, -4.0]
        chamfer = w[:, 5] > -4.0
        lateral = g * np.where(chamfer, 2e-3, 0.5e-3)
        rot = g * np.where(chamfer, -0.03, 0.05)
        drift = np.where(chamfer, 0.0, 0.5e-3)
        v = np.c_[lateral * w[:, 3] + drift, lateral * w[:, 4], rot * w[:, 0], rot * w[:, 1]]
        W.append(w)
        V.append(v + 1e-4 * rng.normal(size=v.shape))
        ep.append(np.full(per_demo, k))
    return np.vstack(W), np.vstack(V), np.concatenate(ep)


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", help=".npz with W, V, episode")
    ap.add_argument("--heldout", type=int, default=10, help="held-out demonstrations")
    ap.add_argument("--components", type=int, default=15)
    ap.add_argument("--kp", type=float, nargs=6, default=[0.5, 0.5, 0.5, 40.0, 40.0, 40.0])
    ap.add_argument("--ki", type=float, nargs=6, default=[2.0, 2.0, 2.0, 400.0, 400.0, 400.0])
    ap.add_argument("--kd", type=float, nargs=6, default=[0.2, 0.2, 0.2, 30.0, 30.0, 30.0])
    ap.add_argument("--servo", type=float, nargs=6, default=[8e2, 8e2, 8e2, 7e5, 7e5, 7e5],
                    help="servo stiffness K_s of the sampled loop (N·m/rad ×3, N/m ×3)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    if args.data:
        with np.load(args.data, allow_pickle=False) as d:
            W, V, ep = d["W"], d["V"], d["episode"]
    else:
        W, V, ep = synthetic_demonstrations(np.random.default_rng(args.seed))
    test = np.isin(ep, np.unique(ep)[-args.heldout:])
    K_P, K_I, K_d = (np.diag(k) for k in (args.kp, args.ki, args.kd))
    loop = dict(servo_stiffness=np.array(args.servo), period=1e-3, filter_time_constant=0.0, delay_steps=2,
                sensor_filter_time_constant=5e-3)
    results = {}
    for name in ("unconstrained", "3.16", "dissipation", "dissipation+sampled"):
        t0 = time.perf_counter()
        if name == "unconstrained":
            m = fit_gmr(W[~test], V[~test], n_components=args.components, random_state=args.seed)
        else:
            extra = loop if name == "dissipation+sampled" else {}
            m = fit_stable_gmr(W[~test], V[~test], K_P, K_d, condition=name.split("+")[0],
                               n_components=args.components, random_state=args.seed, **extra)
        t_fit = time.perf_counter() - t0
        err = np.abs(m.predict(W[test]) - V[test]).mean(axis=0)
        rep = lyapunov_check(m, K_P, K_I, K_d, **loop)
        results[name] = {
            "heldout_error_mm_s": [float(1e3 * err[0]), float(1e3 * err[1])],
            "heldout_error_mrad_s": [float(1e3 * err[2]), float(1e3 * err[3])],
            "fit_s": t_fit,
            "stable": rep.stable,
            "certificate": rep.certificate,
            "failing": [k for k, c in rep.conditions.items() if not c.holds],
        }
    base = np.mean(results["unconstrained"]["heldout_error_mm_s"])
    base_r = np.mean(results["unconstrained"]["heldout_error_mrad_s"])
    for name in ("3.16", "dissipation", "dissipation+sampled"):
        results[name]["translational_error_ratio"] = float(np.mean(results[name]["heldout_error_mm_s"]) / base)
        results[name]["rotational_error_ratio"] = float(np.mean(results[name]["heldout_error_mrad_s"]) / base_r)
    out = {"data": args.data or "synthetic", "train_samples": int((~test).sum()), "heldout_samples": int(test.sum()),
           "fits": results}
    print(json.dumps(out, indent=2))
    return out


if __name__ == "__main__":
    main()
