"""Independent trials in parallel: ``map_trials`` maps a module-level function over items, with a progress bar, in a
spawn-started process pool of J workers (Drake's ``MonteCarloSimulation`` is serial from Python), or as Ray tasks.

The backend is chosen once per process by :func:`configure_backend` (``scenario_main`` does it from ``--backend`` and
``--address``); callers of ``map_trials`` do not change.  ``"process"`` (the default) is the process pool.  ``"ray"``
runs every trial as a Ray task, at most ``jobs`` at a time, on a local Ray instance of ``jobs`` CPUs or on an existing
cluster.  Both send ``fn`` and the items with the standard pickle, by reference: a Ray worker imports ``fn``'s module
(the editable install; on a cluster every machine needs the same checkout installed) and builds its own diagrams
exactly as a pool worker does.  A function of a scenario run as ``python -m scenarios.NAME`` (module ``__main__``) is
sent as ``scenarios.NAME``'s, as the spawn pool re-imports the main module.  Ray trials run on one BLAS thread, as
the project's dense-algebra entry points do in the pool too (``leafsystems/common/blas.py``: more threads only spin
on its small matrices, and J workers share J cores), so the same seeds give the pool's results.
"""

import importlib
import io
import logging
import multiprocessing
import pickle
import socket
import sys
import types
from concurrent.futures import ProcessPoolExecutor
from typing import Callable, Iterable

from tqdm import tqdm

__all__ = ["map_trials", "configure_backend", "shutdown_backend", "current_backend", "BackendUnavailable",
           "BACKENDS"]

BACKENDS = ("process", "ray")
RAY_PIP = "pip install -e '.[cluster]'"  # the optional extra that pins ray
# Set in every Ray worker of a job this module starts or connects, before numpy loads its BLAS (a library loaded
# later in a trial reads them too); the task itself also limits the loaded BLAS libraries to one thread.
_ONE_THREAD_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


class BackendUnavailable(RuntimeError):
    """A backend that cannot run here (``ray`` is not installed); the message says what to install."""


class _Backend:
    name = "process"
    started_ray = False  # this module called ray.init (so shutdown_backend calls ray.shutdown)
    remote = None  # the Ray remote function of _ray_trial


_BACKEND = _Backend()


def _import_ray():
    try:
        import ray
    except ImportError as e:
        raise BackendUnavailable(f"--backend ray needs Ray, which is not importable here ({e}); install it with: "
                                 f"{RAY_PIP}") from None
    return ray


def configure_backend(name: str = "process", address: str | None = None, jobs: int = 1) -> None:
    """Selects where :func:`map_trials` runs trials in this process from now on.

    ``name="process"``: the spawn-started process pool (``address`` must be None).  ``name="ray"``: Ray tasks; with
    ``address=None`` a local Ray instance of ``jobs`` CPUs is started (no dashboard) unless this process is already
    connected to Ray, else ``ray.init(address=address)`` connects to a running cluster (``"auto"``, ``"HOST:PORT"``
    or ``"ray://HOST:PORT"``); the workers of a Ray job started here get ``OMP/OPENBLAS/MKL_NUM_THREADS=1``.  Raises
    ``ValueError`` for an unknown backend, an ``address`` without ``"ray"`` or of another form, or ``jobs < 1``,
    :class:`BackendUnavailable` when ``ray`` is not importable, and ``ConnectionError`` when nothing answers at
    ``address`` (or ``"auto"`` finds no cluster).  :func:`shutdown_backend` ends a Ray instance or connection made
    here.
    """
    if name not in BACKENDS:
        raise ValueError(f"backend {name!r} is not one of {', '.join(BACKENDS)}")
    if address is not None and name != "ray":
        raise ValueError(f"--address {address!r} needs --backend ray")
    if int(jobs) < 1:
        raise ValueError(f"jobs must be >= 1, got {jobs}")
    if name == "process":
        _BACKEND.name = "process"
        return
    ray = _import_ray()
    if not ray.is_initialized():
        runtime_env = {"env_vars": dict(_ONE_THREAD_ENV)}
        if address is None:
            ray.init(num_cpus=int(jobs), include_dashboard=False, runtime_env=runtime_env,
                     logging_level=logging.WARNING)
        elif address != "auto" and not _listening(address):
            raise ConnectionError(f"nothing answers at {address}")  # ray.init would wait for it indefinitely
        elif address.startswith("ray://"):  # Ray Client: the remaining ray.init options would go to the server
            ray.init(address=address, runtime_env=runtime_env)
        else:
            ray.init(address=address, runtime_env=runtime_env, logging_level=logging.WARNING)
        _BACKEND.started_ray = True
    if _BACKEND.remote is None:
        _BACKEND.remote = ray.remote(num_cpus=1)(_ray_trial)
    _BACKEND.name = "ray"


def _listening(address: str, timeout_s: float = 10.0) -> bool:
    """Whether a TCP connection to ``HOST:PORT`` (or ``ray://HOST:PORT``) opens within ``timeout_s``; ValueError
    for an address of neither form."""
    host, sep, port = address.removeprefix("ray://").rpartition(":")
    if not (sep and host and port.isdigit()):
        raise ValueError(f"--address {address!r}: expected auto, HOST:PORT or ray://HOST:PORT")
    try:
        socket.create_connection((host, int(port)), timeout=timeout_s).close()
    except OSError:
        return False
    return True


def shutdown_backend() -> None:
    """Back to the process pool; shuts Ray down (``ray.shutdown()``) if :func:`configure_backend` started it."""
    if _BACKEND.started_ray:
        import ray

        ray.shutdown()
    _BACKEND.name, _BACKEND.started_ray, _BACKEND.remote = "process", False, None


def current_backend() -> str:
    """The backend :func:`map_trials` uses now: ``"process"`` or ``"ray"``."""
    return _BACKEND.name


def map_trials(fn: Callable, items: Iterable, jobs: int = 1, desc: str = "trials", first_meshcat=None) -> list:
    """``[fn(item) for item in items]`` with a progress bar; with ``jobs > 1`` in a spawn-started process pool, or,
    after ``configure_backend("ray", ...)``, as Ray tasks (at most ``jobs`` running at a time).

    Drake's ``MonteCarloSimulation`` is serial from Python; a process pool is how independent trials use both cores.
    ``fn`` must be a module-level function (it is pickled to the workers).  With ``first_meshcat`` (a Meshcat, e.g.
    ``ctx.recording_meshcat()``) the first item runs in this process as ``fn(items[0], first_meshcat)``, recorded into
    it, while the pool (or Ray) runs the others; the results are those of ``fn(item)`` when a trial's outcome does not
    depend on the Meshcat it draws into.
    """
    items = list(items)
    if not items:
        return []
    if _BACKEND.name == "ray":
        return _map_ray(fn, items, jobs, desc, first_meshcat)
    if first_meshcat is not None:
        if jobs <= 1 or len(items) == 1:
            first = fn(items[0], first_meshcat)
            return [first] + map_trials(fn, items[1:], 1, desc)
        ctx = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(max_workers=min(jobs, len(items) - 1), mp_context=ctx) as pool:
            rest = pool.map(fn, items[1:])  # submitted now: the pool works while this process records the first
            first = fn(items[0], first_meshcat)
            return [first] + list(tqdm(rest, total=len(items) - 1, desc=desc, leave=False, file=sys.stderr))
    if jobs <= 1 or len(items) <= 1:
        return [fn(item) for item in tqdm(items, desc=desc, leave=False, file=sys.stderr)]
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=jobs, mp_context=ctx) as pool:
        return list(tqdm(pool.map(fn, items), total=len(items), desc=desc, leave=False, file=sys.stderr))


# --- the Ray backend -------------------------------------------------------------------------------------------------


def _attr(module: str, qualname: str):
    """``module.qualname`` (the module imported if need be): how a pickled reference is resolved."""
    obj = importlib.import_module(module)
    for part in qualname.split("."):
        obj = getattr(obj, part)
    return obj


class _RenamingPickler(pickle.Pickler):
    """The standard pickle, except that module-level classes and functions of module ``src`` are pickled as
    references into module ``dst`` (``__main__`` -> ``scenarios.NAME`` to a worker, and back)."""

    def __init__(self, file, src: str, dst: str):
        super().__init__(file, protocol=pickle.HIGHEST_PROTOCOL)
        self._src, self._dst = src, dst

    def reducer_override(self, obj):
        if not isinstance(obj, (type, types.FunctionType)) or getattr(obj, "__module__", None) != self._src:
            return NotImplemented
        qualname = getattr(obj, "__qualname__", "")
        try:
            found = _attr(self._src, qualname)
        except (AttributeError, ImportError, ValueError):
            return NotImplemented  # a lambda or a local: the standard pickle's own error names it
        return (_attr, (self._dst, qualname)) if found is obj else NotImplemented


def _dumps(obj, src: str | None, dst: str | None) -> bytes:
    if src is None:
        return pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
    buf = io.BytesIO()
    _RenamingPickler(buf, src, dst).dump(obj)
    return buf.getvalue()


def _main_module_name() -> str | None:
    """The importable name of this process's ``__main__`` (``scenarios.NAME`` under ``python -m``), else None."""
    spec = getattr(sys.modules.get("__main__"), "__spec__", None)
    name = getattr(spec, "name", None)
    return name if name and name != "__main__" else None


def _ray_trial(payload: bytes, main_name: str | None) -> bytes:
    """Runs in a Ray worker: unpickles ``(fn, item)`` (importing ``fn``'s module) and returns ``fn(item)`` pickled,
    computed on one BLAS thread."""
    from threadpoolctl import threadpool_limits

    fn, item = pickle.loads(payload)
    with threadpool_limits(limits=1, user_api="blas"):  # the libraries loaded by now; _ONE_THREAD_ENV for later ones
        result = fn(item)
    return _dumps(result, main_name, "__main__" if main_name else None)


def _map_ray(fn: Callable, items: list, jobs: int, desc: str, first_meshcat) -> list:
    """``map_trials`` on Ray: ``items`` (but the first, with ``first_meshcat``) as tasks of ``_ray_trial``, at most
    ``jobs`` in flight, the bar advancing as they finish; the results in item order."""
    import ray

    if not ray.is_initialized() or _BACKEND.remote is None:
        raise RuntimeError("map_trials: the Ray backend is selected but Ray is not running (call configure_backend)")
    main_name = _main_module_name()
    if getattr(fn, "__module__", None) == "__main__" and main_name is None:
        raise ValueError(f"map_trials on Ray: {getattr(fn, '__qualname__', fn)!r} is defined in a script run by "
                         f"path; run it as a module (python -m PACKAGE.MODULE) so Ray workers can import it")
    local = items[0] if first_meshcat is not None else None
    todo = list(range(1 if first_meshcat is not None else 0, len(items)))
    results: list = [None] * len(items)
    pending: dict = {}  # ObjectRef -> item index
    window = max(1, int(jobs))

    def submit():
        while todo and len(pending) < window:
            i = todo.pop(0)
            payload = _dumps((fn, items[i]), "__main__" if main_name else None, main_name)
            pending[_BACKEND.remote.remote(payload, main_name)] = i

    try:
        submit()  # Ray works while this process records the first item
        if first_meshcat is not None:
            results[0] = fn(local, first_meshcat)
        with tqdm(total=len(todo) + len(pending), desc=desc, leave=False, file=sys.stderr) as bar:
            while pending:
                done, _ = ray.wait(list(pending), num_returns=1)
                for ref in done:
                    results[pending.pop(ref)] = pickle.loads(ray.get(ref))  # a trial's exception is raised here
                    bar.update(1)
                submit()
    except Exception:
        # A trial failed: let the (at most jobs - 1) tasks still in flight finish, then raise.  Not ray.cancel: in
        # Ray 2.60 cancelling a task whose reply is arriving fails a check in the driver's task manager ("Tried to
        # complete task that was not pending"), which aborts this process (docs/notes/station.md, "Ray").
        if pending:
            ray.wait(list(pending), num_returns=len(pending))
        raise
    except BaseException:  # Ctrl-C: the user is leaving; do not wait for the trials in flight
        for ref in pending:
            ray.cancel(ref)
        raise
    return results
