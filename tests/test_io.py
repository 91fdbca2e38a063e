import json

import numpy as np
import pytest

from leafsystems.common.io import atomic_save_npz, atomic_write_json, load_npz, read_json


def test_npz_round_trip_and_foreign_file_refused(tmp_path):
    a = np.random.default_rng(0).normal(size=(3, 4))
    atomic_save_npz(tmp_path / "m.npz", "test-model-v1", a=a, n=np.int64(3))
    back = load_npz(tmp_path / "m.npz", "test-model-v1")
    np.testing.assert_array_equal(back["a"], a)
    assert int(back["n"]) == 3
    with pytest.raises(ValueError, match="not a 'other-v1' file"):
        load_npz(tmp_path / "m.npz", "other-v1")
    np.savez(tmp_path / "foreign.npz", a=a)
    with pytest.raises(ValueError, match="format tag: None"):
        load_npz(tmp_path / "foreign.npz", "test-model-v1")
    (tmp_path / "junk.npz").write_text("not a zip")
    with pytest.raises(ValueError, match="cannot be read"):
        load_npz(tmp_path / "junk.npz", "test-model-v1")
    assert not list(tmp_path.glob(".*.tmp"))  # no temporary left behind


def test_json_round_trip_tagged(tmp_path):
    atomic_write_json(tmp_path / "x.json", {"v": np.float64(1.5), "arr": np.arange(3)}, fmt="thing-v1")
    assert json.loads((tmp_path / "x.json").read_text())["__format__"] == "thing-v1"
    assert read_json(tmp_path / "x.json", "thing-v1") == {"v": 1.5, "arr": [0, 1, 2]}
    with pytest.raises(ValueError):
        read_json(tmp_path / "x.json", "other-v1")


def test_json_writes_null_for_nan_and_reads_it_back_as_nan(tmp_path):
    path = tmp_path / "r.json"
    atomic_write_json(path, {"a": float("nan"), "b": [1.0, np.inf, np.float64(-np.inf)], "c": np.array([np.nan, 2.0]),
                             "d": None, "e": "x"})
    text = path.read_text()
    assert "NaN" not in text and "Infinity" not in text
    assert json.loads(text) == {"a": None, "b": [1.0, None, None], "c": [None, 2.0], "d": None, "e": "x"}
    back = read_json(path, null_as_nan=True)
    assert np.isnan(back["a"]) and back["b"][0] == 1.0 and np.isnan(back["b"][1]) and back["e"] == "x"
