"""The default stopping test of SPR (``SprParams.converge = "step"``) against the former relative-Q̃ test."""
import numpy as np

from leafsystems.registration import shapes
from leafsystems.registration.params import SprParams
from leafsystems.registration.spr import register

OLD = dict(converge="q", tol=1e-6)  # the default test before (docs/notes/registration.md, "The default stopping test")


def _error(TX, truth):
    scale = np.sqrt(np.mean(np.sum((truth - truth.mean(0)) ** 2, axis=1)))
    return float(np.mean(np.linalg.norm(TX - truth, axis=1)) / scale)


def test_default_test_stops_quickly_on_a_converged_warm_start():
    """Registering a converged fit T(X) onto the same Y from its own σ² (a tracker's next frame with nothing moved)
    stops within 12 iterations each time, in under half the relative-Q̃ test's iterations at 1e-6 in total, and ends
    within 2 % of the RMS radius of where that test ends."""
    it_new = it_old = 0
    for seed in range(8):
        X, Y, _ = shapes.make_trial("fish" if seed % 2 else "character", "deformation", 2.0, 2.0, seed)
        first = register(X, Y)
        assert first.converged
        again = register(first.X_warped, Y, SprParams(sigma2_init=first.sigma2))
        old = register(first.X_warped, Y, SprParams(sigma2_init=first.sigma2, **OLD))
        assert again.converged and again.iterations <= 12, again.iterations
        it_new, it_old = it_new + again.iterations, it_old + old.iterations
        scale = np.sqrt(np.mean(np.sum((X - X.mean(0)) ** 2, axis=1)))
        rms = np.sqrt(np.mean(np.sum((again.X_warped - old.X_warped) ** 2, axis=1)))
        assert rms < 0.02 * scale, rms / scale  # ~10 steps of tol = 1e-3 left at a contraction of 0.9
    assert it_new < 0.5 * it_old, (it_new, it_old)


def test_default_test_keeps_the_accuracy_of_the_relative_q_test():
    """On CHUI-like synthetic trials (deformation, occlusion, outliers, noise) the default test's mean error is
    within 5 % of the relative-Q̃ test's at 1e-6, and it runs fewer EM iterations in total."""
    err_new, err_old, it_new, it_old = [], [], 0, 0
    rng = np.random.default_rng(3)
    for shape in ("fish", "character"):
        for family, level in (("deformation", 4.0), ("occlusion", 0.3), ("outliers", 1.0), ("noise", 2.0)):
            for seed in range(3):
                fam = "deformation" if family == "noise" else family
                X, Y, truth = shapes.make_trial(shape, fam, level, 2.0, 100 * seed + len(family))
                if family == "noise":
                    Y = Y + 0.02 * rng.normal(size=Y.shape)
                new, old = register(X, Y), register(X, Y, SprParams(**OLD))
                err_new.append(_error(new.X_warped, truth))
                err_old.append(_error(old.X_warped, truth))
                it_new += new.iterations
                it_old += old.iterations
    assert np.mean(err_new) <= 1.05 * np.mean(err_old), (np.mean(err_new), np.mean(err_old))
    assert it_new < 0.8 * it_old, (it_new, it_old)
