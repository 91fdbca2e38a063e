"""SPR's EM outlier weight ("auto") against a fixed one, the probreg BCPD peer, the Chui–Rangarajan loader and its
occlusion correspondences, and the CHUI part of scenarios.registration_benchmark under --quick."""
import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from leafsystems.registration import chui, shapes
from leafsystems.registration.params import SprParams
from leafsystems.registration.peers import bcpd_register
from leafsystems.registration.spr import register
from scenarios import registration_benchmark as rb

CHUI_DIR = rb.REPO_ROOT / rb.RegistrationBenchmarkConfig().chui_dir  # the scenario's default data folder
HAVE_PROBREG = importlib.util.find_spec("probreg") is not None  # the optional 'peers' extra
needs_chui = pytest.mark.skipif(not (CHUI_DIR / "fish_def_1.npz").is_file(), reason=f"no CHUI data in {CHUI_DIR}")


def _err(TX, truth):
    return float(np.mean(np.linalg.norm(TX - truth, axis=1)))


def test_estimate_w_auto_beats_fixed_w_on_planted_outliers():
    """2 N uniform outliers around a deformed fish: "auto" estimates μ and lands far closer than μ = 0.1 fixed;
    on the clean target it keeps μ = w and gives the fixed-μ result exactly."""
    for seed in range(3):
        X, Y, truth = shapes.make_trial("fish", "outliers", 2.0, 2.0, [seed])
        auto = register(X, Y, SprParams(estimate_w="auto"))
        fixed = register(X, Y, SprParams(estimate_w=False))
        assert auto.w > 0.5 > fixed.w  # 2/3 of the target are outliers
        assert _err(auto.X_warped, truth) < 0.5 * _err(fixed.X_warped, truth)
        Xc, Yc, _ = shapes.make_trial("fish", "deformation", 2.0, 2.0, [seed])
        a, f = register(Xc, Yc, SprParams(estimate_w="auto")), register(Xc, Yc, SprParams(estimate_w=False))
        assert a.w == 0.1
        np.testing.assert_array_equal(a.X_warped, f.X_warped)
    with pytest.raises(ValueError, match="estimate_w"):
        SprParams(estimate_w="yes").validate()


def test_bcpd_peer_runs_and_follows_a_shift():
    pytest.importorskip("probreg")
    X = shapes.fish()
    shift = np.array([0.3, -0.2])
    TX = bcpd_register(X, X + shift)
    assert TX.shape == X.shape and np.all(np.isfinite(TX))
    assert _err(TX, X + shift) < 0.5 * _err(X, X + shift)  # moved most of the way
    with pytest.raises(ValueError, match="frame"):
        bcpd_register(X, X, frame="target")


def _occluded_case(rng, shuffle):
    """A smoothly deformed fish without one contiguous part (the nearest 30 % to a random point), rows shuffled."""
    X = shapes.fish()
    Y = shapes.deform(X, rng, 2.0)
    centre = Y[rng.integers(len(Y))]
    keep = np.sort(np.argsort(np.linalg.norm(Y - centre, axis=1))[int(0.3 * len(Y)):])
    rows = rng.permutation(keep) if shuffle else keep
    return X, Y[rows], rows, Y


def test_occlusion_rows_on_synthetic_cases():
    """From the true warp of every source point the rows come out exactly, in order or shuffled; from SPR's T(X)
    (what the loader does) the rows found score a thin-plate residual no better than the truth's and lie within
    about one contour spacing of the true ones (the slide along the contour next to the cut that
    docs/notes/registration.md describes)."""
    from scipy.interpolate import RBFInterpolator

    rng = np.random.default_rng(4)
    spacing = np.median(np.linalg.norm(np.diff(shapes.fish(), axis=0), axis=1))
    for shuffle in (False, True, True, True):
        X, Yo, rows, Y = _occluded_case(rng, shuffle)
        found, residual = chui.match_rows(X, Yo, Y)
        np.testing.assert_array_equal(found, rows)
        found, residual = chui.occlusion_rows(X, Yo)
        assert len(np.unique(found)) == len(rows)
        f = RBFInterpolator(X[rows], Yo, kernel="thin_plate_spline", smoothing=chui._TPS_SMOOTHING[-1])
        assert float(np.mean(np.linalg.norm(f(X[rows]) - Yo, axis=1))) <= residual + 1e-12
        assert np.mean(np.linalg.norm(X[found] - X[rows], axis=1)) < 2.0 * spacing


@needs_chui
def test_chui_loader_shapes():
    s = chui.load_chui(CHUI_DIR, "fish", "outlier", 3, samples=2)
    assert len(s) == 2
    assert s[0].x.shape == (98, 2) and s[0].y.shape == (196, 2) and s[0].truth.shape == (98, 2)
    np.testing.assert_array_equal(s[0].rows, np.arange(98))
    np.testing.assert_array_equal(s[0].y[:98], s[0].truth)  # outliers appended after the first n rows
    occ = chui.load_chui(CHUI_DIR, "chinese", "occlusion", 4, samples=2)
    for o in occ:
        assert o.x.shape == (105, 2) and o.truth.shape == o.y.shape == (74, 2)
        assert len(np.unique(o.rows)) == 74 and o.rows.max() < 105
    full = chui.load_chui(CHUI_DIR, "fish", "occlusion", 1, samples=3)  # nothing occluded: rows are the identity
    for o in full:
        np.testing.assert_array_equal(o.rows, np.arange(98))
    assert len(chui.load_chui(CHUI_DIR, "fish", "def", 1)) == 60
    with pytest.raises(ValueError, match="level"):
        chui.chui_path(CHUI_DIR, "fish", "def", 6)
    with pytest.raises(ValueError, match="not found"):
        chui.chui_path(CHUI_DIR / "missing", "fish", "def", 1)


@needs_chui
def test_benchmark_quick_chui_two_samples(tmp_path):
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text("generated: false\nchui_kinds: [outlier, occlusion]\nchui_levels: [5]\nchui_shapes: [fish]\n")
    out = tmp_path / "out"
    rb.main(["--quick", "--no-replay", "--out", str(out), "--config", str(cfg), "--chui-dir", str(CHUI_DIR)])
    s = json.loads((out / "results.json").read_text())["summary"]
    assert s["chui_samples_per_file"] == 2
    for kind in ("outlier", "occlusion"):
        row = s[f"chui/fish/{kind}/5"]
        ran = ("spr", "cpd") + (("bcpd",) if HAVE_PROBREG else ())
        assert set(row) - {"rows_fit_residual_median"} == set(ran)  # BCPD is left out, not faked, without probreg
        for m in ran:
            assert np.isfinite(row[m]["error"]) and row[m]["error"] > 0 and row[m]["time_ms"] > 0
        assert (out / f"chui_{kind}.png").stat().st_size > 5000
        assert "spr_le_cpd_all_levels" in s[f"chui/fish/{kind}/targets"]
    with pytest.raises(SystemExit):
        rb.main(["--quick", "--out", str(out), "--config", str(cfg), "--chui-dir", str(tmp_path / "nothing")])
