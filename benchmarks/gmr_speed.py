"""Cost of one GMR prediction (Eq. 3.6) against the ``gmr`` library, run on demand: ``python -m benchmarks.gmr_speed``.

A 15-component model is fitted (:func:`leafsystems.admittance.gmr.fit_gmr`) to seeded synthetic 6-wrench → 4-velocity
data; then both implementations predict the same wrenches, one wrench per call (the 1 kHz controller's case) and as one
batch.
The figure that matters is the *ratio* measured in the same run (the machine is shared, absolute times are noisy);
the target is ≤ 30 µs per single-wrench call.  Single BLAS thread.
"""
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
from gmr import GMM  # noqa: E402
from threadpoolctl import threadpool_limits  # noqa: E402

from leafsystems.admittance.gmr import fit_gmr  # noqa: E402


def _per_call_us(fn, inputs, repeats: int) -> float:
    """Best of ``repeats`` passes over ``inputs`` (one call per input), in µs per call."""
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        for x in inputs:
            fn(x)
        best = min(best, (time.perf_counter() - t0) / len(inputs))
    return best * 1e6


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--components", type=int, default=15)
    ap.add_argument("--samples", type=int, default=5000, help="training samples for the fit")
    ap.add_argument("--queries", type=int, default=200)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    W = rng.normal(size=(args.samples, 6)) * np.r_[0.05, 0.05, 0.01, 2.0, 2.0, 4.0] + np.r_[0, 0, 0, 0, 0, -6.0]
    gain = np.where(W[:, 5] > -6.0, 2e-3, 0.5e-3)
    V = np.c_[gain * W[:, 3], gain * W[:, 4], 0.05 * W[:, 0], 0.05 * W[:, 1]] + 1e-4 * rng.normal(size=(len(W), 4))
    with threadpool_limits(1):
        m = fit_gmr(W, V, n_components=args.components, random_state=args.seed)
        ref = GMM(m.n_components, priors=m.priors, means=m.means, covariances=m.covariances)
        idx = np.arange(6)
        Q = W[rng.choice(len(W), args.queries, replace=False)]
        ours = _per_call_us(m.predict, Q, args.repeats)
        theirs = _per_call_us(lambda x: ref.predict(idx, x[None]), Q, max(1, args.repeats // 2))
        t0 = time.perf_counter()
        batch_ours = m.predict(Q)
        t_batch_ours = time.perf_counter() - t0
        t0 = time.perf_counter()
        batch_ref = ref.predict(idx, Q)
        t_batch_ref = time.perf_counter() - t0
    single = np.array([m.predict(x) for x in Q])
    out = {
        "components": m.n_components,
        "single_us": {"leafsystems.admittance.gmr": ours, "gmr.GMM.predict": theirs},
        "single_ratio_gmr_over_ours": theirs / ours,
        "single_target_us": 30.0,
        "single_target_met": bool(ours <= 30.0),
        "batch_us_per_wrench": {"leafsystems.admittance.gmr": t_batch_ours / len(Q) * 1e6,
                                "gmr.GMM.predict": t_batch_ref / len(Q) * 1e6},
        "max_abs_difference": float(max(np.abs(batch_ours - batch_ref).max(), np.abs(single - batch_ref).max())),
    }
    print(json.dumps(out, indent=2))
    return out


if __name__ == "__main__":
    main()
