"""Independent trials in parallel: ``map_trials`` maps a module-level function over items, with a progress bar, in a
spawn-started process pool of J workers (Drake's ``MonteCarloSimulation`` is serial from Python)."""

import multiprocessing
import sys
from concurrent.futures import ProcessPoolExecutor
from typing import Callable, Iterable

from tqdm import tqdm

__all__ = ["map_trials"]


def map_trials(fn: Callable, items: Iterable, jobs: int = 1, desc: str = "trials", first_meshcat=None) -> list:
    """``[fn(item) for item in items]`` with a progress bar; with ``jobs > 1`` in a spawn-started process pool.

    Drake's ``MonteCarloSimulation`` is serial from Python; a process pool is how independent trials use both cores.
    ``fn`` must be a module-level function (it is pickled to the workers).  With ``first_meshcat`` (a Meshcat, e.g.
    ``ctx.recording_meshcat()``) the first item runs in this process as ``fn(items[0], first_meshcat)``, recorded into
    it, while the pool runs the others; the results are those of ``fn(item)`` when a trial's outcome does not depend
    on the Meshcat it draws into.
    """
    items = list(items)
    if not items:
        return []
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
