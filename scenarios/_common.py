"""What every scenario shares: the command line, typed YAML configs, the out folder, trial pools and replays.

A scenario module defines a config ``@dataclass`` and a ``run(config, ctx) -> dict`` returning the results; its
``__main__`` block calls :func:`scenario_main`.  Common flags::

    --quick        small sizes (< 2 min)          --trials N   number of independent trials
    --seed S       base seed                      --jobs J     J trials at a time (J pool workers / Ray tasks)
    --out DIR      default out/NAME/              --meshcat    serve Meshcat live and print its URL
    --config FILE  YAML overriding the defaults   --no-replay  skip the Meshcat recording (replay.html)
    --backend B    process (default) or ray       --address A  Ray cluster (auto, HOST:PORT, ray://HOST:PORT)

``--backend ray`` runs the trials of :func:`map_trials` as Ray tasks, on a local Ray instance of J CPUs or, with
``--address``, on a running cluster (:func:`leafsystems.common.parallel.configure_backend`); same seeds, same results.

The defaults of a scenario come from its dataclass, then from ``scenarios/NAME.yaml`` if present, then from
``--config``; all three are loaded with :func:`pydrake.common.yaml.yaml_load_typed` into the dataclass.
``results.json`` always has a top-level ``"summary"`` object of named figures.  ``replay.html`` (unless
``--no-replay``) is a Meshcat recording of the scenario's work, the camera framing its work cell (:func:`frame_camera`).
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
import time
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence


from leafsystems.common.io import atomic_write_json
from leafsystems.common.parallel import (BACKENDS, RAY_PIP, BackendUnavailable, configure_backend, map_trials,
                                         shutdown_backend)

__all__ = ["ScenarioContext", "ConfigError", "scenario_main", "load_config", "map_trials", "save_figure",
           "frame_camera", "frame_station", "show_in_turn", "STATION_VIEW"]

SCENARIO_DIR = Path(__file__).resolve().parent


@dataclass
class ScenarioContext:
    """Run-time options of one scenario run (everything that is not the experiment's config)."""

    name: str
    out_dir: Path
    quick: bool = False
    trials: int | None = None
    seed: int = 0
    jobs: int = 1
    meshcat: Any = None  # pydrake.geometry.Meshcat or None; always optional
    replay: bool = True

    def trials_or(self, default: int, quick_default: int) -> int:
        """The trial count: ``--trials`` if given, else ``quick_default`` under ``--quick``, else ``default``."""
        if self.trials is not None:
            return self.trials
        return quick_default if self.quick else default

    def recording_meshcat(self):
        """The Meshcat to record a replay into (the live one, or a private headless one), or None with --no-replay."""
        if self.meshcat is not None:
            return self.meshcat
        if not self.replay:
            return None
        from pydrake.geometry import Meshcat

        self.meshcat = Meshcat()
        return self.meshcat

    def save_replay(self, meshcat=None) -> Path | None:
        """Writes ``replay.html`` (Meshcat's self-contained ``StaticHtml()``) to the out folder."""
        meshcat = meshcat if meshcat is not None else self.meshcat
        if meshcat is None:
            return None
        path = self.out_dir / "replay.html"
        path.write_text(meshcat.StaticHtml())
        return path


class ConfigError(ValueError):
    """A config file that does not exist, does not parse, or names keys the scenario's config does not have."""


def _unknown_keys(data, schema, where: str = "") -> list[str]:
    """The keys of the YAML mapping ``data`` that the dataclass ``schema`` (recursively) does not have, each with the
    valid keys at its level, e.g. ``"station.bogus (valid: arms, controller_period, …)"``."""
    if not (dataclasses.is_dataclass(schema) and isinstance(data, dict)):
        return []
    hints = typing.get_type_hints(schema)
    fields = {f.name: hints.get(f.name, f.type) for f in dataclasses.fields(schema)}
    out = []
    for key, value in data.items():
        path = f"{where}{key}"
        if key not in fields:
            out.append(f"{path!r} (valid{' under ' + repr(where[:-1]) if where else ''}: {', '.join(fields)})")
        elif dataclasses.is_dataclass(fields[key]):
            out += _unknown_keys(value, fields[key], f"{path}.")
    return out


def load_config(config_type: type, name: str | None = None, config_file: str | None = None, data: str | None = None):
    """Loads a typed config: dataclass defaults, then ``scenarios/NAME.yaml``, then ``config_file`` or ``data``.

    Raises :class:`ConfigError` (one line) for a missing file, bad YAML, an unknown key (naming the valid ones) or a
    value of the wrong type.
    """
    import yaml
    from pydrake.common.yaml import yaml_load_typed

    config = config_type()
    default_file = SCENARIO_DIR / f"{name}.yaml" if name else None
    sources = []
    if default_file is not None and default_file.exists():
        sources.append((str(default_file), default_file.read_text()))
    if config_file is not None:
        if not Path(config_file).is_file():
            raise ConfigError(f"--config: no such file {str(config_file)!r}")
        sources.append((str(config_file), Path(config_file).read_text()))
    if data is not None:
        sources.append(("<data>", data))
    for where, text in sources:
        try:
            parsed = yaml.safe_load(text)
        except yaml.YAMLError as e:
            raise ConfigError(f"{where}: not valid YAML ({' '.join(str(e).split())})") from None
        if parsed is None:
            continue
        if not isinstance(parsed, dict):
            raise ConfigError(f"{where}: a config is a mapping of keys to values, got {type(parsed).__name__}")
        unknown = _unknown_keys(parsed, config_type)
        if unknown:
            raise ConfigError(f"{where}: unknown config key {'; '.join(unknown)}")
        try:
            config = yaml_load_typed(schema=config_type, data=text, defaults=config)
        except (RuntimeError, ValueError, TypeError, AssertionError) as e:
            raise ConfigError(f"{where}: a value does not fit the config ({type(e).__name__}: {e})") from None
    return config


def _parser(name: str, description: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=f"python -m scenarios.{name}", description=description)
    p.add_argument("--quick", action="store_true", help="small sizes, finishes in under ~2 minutes")
    p.add_argument("--trials", type=int, default=None, help="number of trials (default: the scenario's)")
    p.add_argument("--seed", type=int, default=0, help="base random seed")
    p.add_argument("--jobs", type=int, default=1, help="independent trials at a time: a pool of J processes, or J "
                                                       "Ray tasks (a local Ray instance of J CPUs)")
    p.add_argument("--backend", choices=BACKENDS, default="process",
                   help="where trials run: a process pool (default) or Ray tasks")
    p.add_argument("--address", default=None, metavar="ADDR",
                   help="with --backend ray: the running Ray cluster to use (auto, HOST:PORT or ray://HOST:PORT; "
                        "default: start a local Ray instance)")
    p.add_argument("--out", type=Path, default=None, help=f"output folder (default out/{name}/)")
    p.add_argument("--meshcat", action="store_true", help="serve Meshcat live and print its URL")
    p.add_argument("--no-replay", action="store_true", help="do not record replay.html")
    p.add_argument("--config", default=None, help="YAML file overriding the scenario config")
    return p


def scenario_main(
    name: str,
    config_type: type,
    run: Callable[[Any, ScenarioContext], dict],
    description: str,
    argv: Sequence[str] | None = None,
    extra_flags: Callable[[argparse.ArgumentParser], Callable[[Any, argparse.Namespace], None]] | None = None,
) -> dict:
    """Parses the common flags, loads the config, runs ``run(config, ctx)`` and writes ``results.json``.

    ``extra_flags(parser)`` may add a scenario's own flags; it returns ``apply(config, args)``, which writes them into
    the loaded config (a ``ValueError`` it raises becomes a one-line usage error)."""
    parser = _parser(name, description)
    apply_extra = extra_flags(parser) if extra_flags is not None else None
    args = parser.parse_args(argv)
    if args.trials is not None and args.trials < 1:
        parser.error("--trials must be >= 1")
    if args.jobs < 1:
        parser.error("--jobs must be >= 1")
    if args.address is not None and args.backend != "ray":
        parser.error(f"--address {args.address} needs --backend ray")
    try:
        config = load_config(config_type, name, args.config)
    except ConfigError as e:
        parser.error(str(e))  # one line on stderr, exit status 2
    if apply_extra is not None:
        try:
            apply_extra(config, args)
        except ValueError as e:
            parser.error(str(e))
    out_dir = (args.out or Path("out") / name).resolve()
    out_dir.mkdir(parents=True, exist_ok=True)
    meshcat = None
    if args.meshcat:
        from pydrake.geometry import StartMeshcat

        meshcat = StartMeshcat()
        print(f"Meshcat: {meshcat.web_url()}", flush=True)
    ctx = ScenarioContext(
        name=name, out_dir=out_dir, quick=args.quick, trials=args.trials, seed=args.seed, jobs=args.jobs,
        meshcat=meshcat, replay=not args.no_replay,
    )
    try:
        configure_backend(args.backend, args.address, args.jobs)
    except BackendUnavailable:
        parser.exit(2, f"{parser.prog}: --backend ray needs Ray, which is not installed: {RAY_PIP}\n")
    except ValueError as e:
        parser.error(str(e))
    except ConnectionError as e:
        parser.exit(2, f"{parser.prog}: --address {args.address}: cannot connect to a Ray cluster "
                       f"({' '.join(str(e).split())})\n")
    t0 = time.perf_counter()
    try:
        results = run(config, ctx)
    finally:
        shutdown_backend()  # ends the Ray instance / connection configure_backend made; back to the process pool
    if "summary" not in results:
        raise RuntimeError(f"scenario {name} returned no 'summary'")
    results = {
        "scenario": name,
        "summary": results["summary"],
        **{k: v for k, v in results.items() if k != "summary"},
        "config": dataclasses.asdict(config),
        "options": {"quick": ctx.quick, "trials": ctx.trials, "seed": ctx.seed, "jobs": ctx.jobs,
                    "backend": args.backend},
        "wall_time_s": time.perf_counter() - t0,
    }
    atomic_write_json(out_dir / "results.json", results)
    replay = ctx.save_replay()
    print(f"\n{name}: results in {out_dir / 'results.json'}")
    for png in sorted(out_dir.glob("*.png")):
        print(f"  plot:   {png}")
    if replay is not None:
        print(f"  replay: {replay}")
    print("summary:")
    for k, v in results["summary"].items():
        print(f"  {k}: {v}")
    if args.meshcat and sys.stdin is not None and sys.stdin.isatty():
        input("Meshcat is still serving; press Enter to exit. ")
    return results


# The camera's offset (m, world) from a station's hole block: past the block (the arm stands at the origin, the block
# on +x), on the -y side, above it, looking back at the arm.
STATION_VIEW = (0.45, -0.55, 0.35)


def frame_camera(meshcat, target_xyz, distance_xyz) -> None:
    """Points Meshcat's camera at ``target_xyz`` (world, m) from ``target_xyz + distance_xyz``
    (``Meshcat.SetCameraPose``); does nothing when ``meshcat`` is None."""
    if meshcat is None:
        return
    import numpy as np

    target = np.asarray(target_xyz, float).reshape(3)
    meshcat.SetCameraPose(target + np.asarray(distance_xyz, float).reshape(3), target)


def frame_station(meshcat, station_cfg, distance_xyz=STATION_VIEW, above: float = 0.1) -> None:
    """The camera on the station's work cell: aimed ``above`` (m) over the hole block's top face
    (``station_cfg.hole``: ``xyz`` raised by ``base_height``), from ``distance_xyz`` away."""
    h = station_cfg.hole
    frame_camera(meshcat, [h.xyz[0], h.xyz[1], h.xyz[2] + h.base_height + above], distance_xyz)


def show_in_turn(meshcat, paths: Sequence[str], times: Sequence[float]) -> None:
    """A flip-book in the running recording (``Meshcat.StartRecording``): ``paths[k]`` is visible from ``times[k]``
    until ``times[k + 1]`` (the last one from its time on) and hidden otherwise; ``times`` increase (s)."""
    if len(paths) != len(times):
        raise ValueError(f"show_in_turn: {len(paths)} paths but {len(times)} times")
    for k, path in enumerate(paths):
        meshcat.SetProperty(path, "visible", bool(times[k] <= 0.0), 0.0)
        meshcat.SetProperty(path, "visible", True, float(times[k]))
        if k + 1 < len(paths):
            meshcat.SetProperty(path, "visible", False, float(times[k + 1]))


def save_figure(fig, ctx: ScenarioContext, filename: str) -> Path:
    """Saves a matplotlib figure as PNG in the out folder and closes it."""
    import matplotlib.pyplot as plt

    path = ctx.out_dir / filename
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return path
