"""Regenerates the shipped learned insertion, ``models/insertion_gmr.npz`` (what ``make demo``'s assembly uses on a clean
clone), and its key ``models/insertion_gmr.json``:

    python -m diagrams.make_insertion_model [--jobs 2] [--demos-dir out/assembly/demos]

It records the demonstrations of the assembly's insertion (:class:`diagrams.assembly_cell.AssemblyCellConfig`'s
``insertion``: the alignment's station, seed 0; cached in ``--demos-dir``, where ``python -m scenarios.assembly``
looks too), fits the certified GMR with :func:`diagrams.insertion_rig.learn` — the code path of the assembly — and writes
both files atomically.  The key records every setting the model depends on, so a change of the defaults without a
regeneration is caught (``tests/test_shipped_model.py``).
"""
import argparse
import dataclasses
import sys
from pathlib import Path

from diagrams.assembly_cell import AssemblyCellConfig
from diagrams.insertion_rig import InsertionConfig, _demo_key, learn, make_controller
from leafsystems.common.io import atomic_write_json
from leafsystems.common.parallel import map_trials

__all__ = ["MODEL", "KEY", "model_key", "make_model"]

MODEL = Path(__file__).resolve().parents[1] / "models" / "insertion_gmr.npz"
KEY = MODEL.with_suffix(".json")
_FIT_FIELDS = ("demonstrations", "heldout", "smoothing_window_s", "n_components", "min_training_force", "reg_covar",
               "ridge", "zero_inputs", "K_P", "K_I", "K_d", "servo_stiffness", "insertion_ft_filter_s")


def model_key(config: InsertionConfig, seed: int = 0) -> dict:
    """The settings a shipped model depends on: the demonstrations' key and the fit's settings."""
    return {"demonstrations": _demo_key(config, seed),
            "fit": {k: getattr(config, k) for k in _FIT_FIELDS}}


def make_model(config: InsertionConfig, demos_dir, seed: int = 0, n_demos: int | None = None, map_fn=map):
    """Records (or reuses) the demonstrations and fits the certified model: (model, its key)."""
    n = config.demonstrations if n_demos is None else n_demos
    n_held = min(config.heldout, n // 3)
    model = learn(config, seed, n, n_held, Path(demos_dir), map_fn)[0]
    make_controller(config, model)  # raises unless certified
    key = model_key(dataclasses.replace(config, demonstrations=n), seed)
    return model, key


def main(argv=None) -> None:
    p = argparse.ArgumentParser(prog="python -m diagrams.make_insertion_model", description=__doc__.splitlines()[0])
    p.add_argument("--jobs", type=int, default=1, help="demonstrations in a pool of J processes")
    p.add_argument("--demos-dir", default="out/assembly/demos", help="where the demonstrations are cached")
    args = p.parse_args(argv)
    if args.jobs < 1:
        p.error("--jobs must be >= 1")
    config = AssemblyCellConfig().insertion
    model, key = make_model(config, args.demos_dir,
                            map_fn=lambda fn, items: map_trials(fn, items, args.jobs, desc="demonstrations"))
    model.save(MODEL)
    atomic_write_json(KEY, {"command": "python -m diagrams.make_insertion_model", **key})
    print(f"wrote {MODEL} and {KEY}", file=sys.stderr)


if __name__ == "__main__":
    main()
