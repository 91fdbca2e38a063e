"""The Ray backend of map_trials: on a local 2-CPU Ray instance the results come back in item order, computed on one
BLAS thread, with the first item recorded locally; a --quick scenario run gives the process pool's results.json
figures exactly; --address without --backend ray and a missing ray stop with one line (exit status 2)."""
import json
import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

from leafsystems.common import parallel
from scenarios._common import scenario_main

try:
    import ray
except ImportError:  # the test extra installs it; the flag errors are tested without it
    ray = None
needs_ray = pytest.mark.skipif(ray is None, reason="ray is not installed (pip install -e '.[test]')")

ROOT = Path(__file__).resolve().parents[1]
# One trial per level of one shape and two methods: 4 registrations (~5 s in a pool of 2).
TINY_BENCHMARK = ("shapes: [fish]\nmethods: [spr, cpd]\ndeformation_levels: [2.0, 4.0]\nocclusion_levels: [0.3]\n"
                  "outlier_levels: [1.0]\nchui: false\n")


def _trial(x, meshcat=None):
    """A pure trial: x², the most BLAS threads any loaded library runs, the worker's OMP_NUM_THREADS, whether it
    was given a Meshcat."""
    from threadpoolctl import threadpool_info

    threads = max([d["num_threads"] for d in threadpool_info() if d["user_api"] == "blas"], default=1)
    return {"x2": x * x, "blas_threads": threads, "omp": os.environ.get("OMP_NUM_THREADS"),
            "recorded": meshcat is not None}


def _fail_on_three(x):
    if x == 3:
        raise ValueError("trial 3 failed")
    return x


@pytest.fixture
def local_ray(monkeypatch):
    """The Ray backend on a local instance of 2 CPUs (no dashboard); its workers can import this test module."""
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(ROOT / "tests"), os.environ.get("PYTHONPATH", "")]))
    parallel.configure_backend("ray", None, jobs=2)
    yield
    parallel.shutdown_backend()


@needs_ray
def test_ray_maps_in_item_order_on_one_blas_thread(local_ray):
    assert parallel.current_backend() == "ray" and ray.is_initialized()
    assert ray.cluster_resources()["CPU"] == 2
    out = parallel.map_trials(_trial, range(7), jobs=2, desc="ray")
    assert [r["x2"] for r in out] == [x * x for x in range(7)]
    assert all(r["blas_threads"] == 1 and r["omp"] == "1" and not r["recorded"] for r in out)
    # first_meshcat: the first item here, given the Meshcat, while Ray runs the others
    out = parallel.map_trials(_trial, [5, 6, 7], jobs=2, first_meshcat="a meshcat")
    assert [r["x2"] for r in out] == [25, 36, 49] and [r["recorded"] for r in out] == [True, False, False]
    assert out[0]["omp"] == os.environ.get("OMP_NUM_THREADS")  # ran in this process
    assert parallel.map_trials(_trial, [], jobs=2) == []
    with pytest.raises(ValueError, match="trial 3 failed"):
        parallel.map_trials(_fail_on_three, range(6), jobs=2)
    parallel.shutdown_backend()
    assert parallel.current_backend() == "process" and not ray.is_initialized()


def _run_benchmark(out: Path, cfg: Path, *flags: str) -> dict:
    cmd = [sys.executable, "-m", "scenarios.registration_benchmark", "--quick", "--trials", "1", "--seed", "3",
           "--jobs", "2", "--no-replay", "--config", str(cfg), "--out", str(out), *flags]
    done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=120, check=False)
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads((out / "results.json").read_text())


@needs_ray
def test_scenario_on_ray_matches_the_process_pool(tmp_path):
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text(TINY_BENCHMARK)
    pool = _run_benchmark(tmp_path / "pool", cfg)
    on_ray = _run_benchmark(tmp_path / "ray", cfg, "--backend", "ray")
    assert pool["options"]["backend"] == "process" and on_ray["options"]["backend"] == "ray"
    assert len(pool["summary"]) == 6  # trials_per_level, four levels, targets
    for key in ("summary", "errors", "standard_errors", "targets"):  # no wall-clock figures among these
        assert on_ray[key] == pool[key], key


@dataclass
class _Cfg:
    n: int = 1


def test_backend_flag_errors_are_one_line_and_exit_2(tmp_path, capsys, monkeypatch):
    def run(argv):
        with pytest.raises(SystemExit) as exit_info:
            scenario_main("x", _Cfg, lambda c, ctx: {"summary": {}}, "test", argv + ["--out", str(tmp_path)])
        assert exit_info.value.code == 2
        return capsys.readouterr().err.strip().splitlines()

    err = run(["--address", "auto"])
    assert "--address auto needs --backend ray" in err[-1] and "Traceback" not in "\n".join(err)
    err = run(["--backend", "dask"])
    assert "--backend" in err[-1] and "invalid choice" in err[-1]
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` now raises ImportError
    err = run(["--backend", "ray", "--jobs", "2"])
    assert len(err) == 1 and "--backend ray needs Ray" in err[0] and "pip install -e '.[cluster]'" in err[0]
    assert parallel.current_backend() == "process"
