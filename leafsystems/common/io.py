"""Atomic, pickle-free persistence of learned models (``.npz`` and JSON).

Every learned artefact in this project is written through these helpers: the data goes to a temporary file in the
destination folder, is flushed, and is then renamed over the target, so a crash never leaves a half-written model.
Each file carries a ``format`` tag naming the writer; loaders call :func:`check_format` and refuse foreign files.
"""
from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any, Mapping

import numpy as np

__all__ = ["atomic_save_npz", "atomic_write_json", "atomic_write_text", "load_npz", "read_json", "check_format"]

_FORMAT_KEY = "__format__"


def _atomic_write(path: Path, write) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """Writes ``text`` (UTF-8) to ``path`` atomically."""
    _atomic_write(Path(path), lambda f: f.write(text.encode("utf-8")))


def atomic_save_npz(path: str | os.PathLike, fmt: str, **arrays: np.ndarray) -> None:
    """Saves ``arrays`` to ``path`` (an ``.npz``) atomically, tagged with the format name ``fmt``."""
    if _FORMAT_KEY in arrays:
        raise ValueError(f"array name {_FORMAT_KEY!r} is reserved")
    payload = {k: np.asarray(v) for k, v in arrays.items()}
    payload[_FORMAT_KEY] = np.array(fmt)
    _atomic_write(Path(path), lambda f: np.savez(f, **payload))


def atomic_write_json(path: str | os.PathLike, obj: Any, fmt: str | None = None) -> None:
    """Writes ``obj`` as JSON to ``path`` atomically; with ``fmt`` the object (a dict) is tagged with it.

    numpy scalars and arrays become numbers and lists; NaN and ±inf become ``null`` (JSON has no NaN; read them back
    as NaN with ``read_json(path, null_as_nan=True)``).
    """
    if fmt is not None:
        if not isinstance(obj, Mapping):
            raise ValueError("obj must be a mapping when fmt is given")
        obj = {**obj, _FORMAT_KEY: fmt}
    text = json.dumps(_jsonable(obj), indent=2, sort_keys=False, allow_nan=False)
    atomic_write_text(path, text)


def _jsonable(o):
    """``o`` with numpy types turned into Python ones and non-finite floats into None."""
    if isinstance(o, Mapping):
        return {k: _jsonable(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_jsonable(v) for v in o]
    if isinstance(o, np.ndarray):
        return _jsonable(o.tolist())
    if isinstance(o, np.generic):
        o = o.item()
    if isinstance(o, float):
        return o if np.isfinite(o) else None
    if o is None or isinstance(o, (str, int, bool)):
        return o
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def _nan_for_null(o):
    if isinstance(o, dict):
        return {k: _nan_for_null(v) for k, v in o.items()}
    if isinstance(o, list):
        return [_nan_for_null(v) for v in o]
    return float("nan") if o is None else o


def check_format(found: str | None, fmt: str, path) -> None:
    """Raises ``ValueError`` unless ``found`` is the format tag ``fmt`` this project wrote."""
    if found != fmt:
        raise ValueError(f"{path}: not a {fmt!r} file written by skill-learning (format tag: {found!r})")


def load_npz(path: str | os.PathLike, fmt: str) -> dict[str, np.ndarray]:
    """Loads an ``.npz`` written by :func:`atomic_save_npz` with format ``fmt`` (never unpickles)."""
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except (OSError, ValueError) as e:
        raise ValueError(f"{path}: cannot be read as .npz ({e})") from e
    tag = arrays.pop(_FORMAT_KEY, None)
    check_format(None if tag is None else str(tag), fmt, path)
    return arrays


def read_json(path: str | os.PathLike, fmt: str | None = None, null_as_nan: bool = False) -> Any:
    """Reads JSON; with ``fmt`` checks (and strips) the format tag; with ``null_as_nan`` every ``null`` becomes NaN
    (the inverse of :func:`atomic_write_json`'s NaN → null, for files that hold only numbers where null appears)."""
    try:
        obj = json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise ValueError(f"{path}: cannot be read as JSON ({e})") from e
    if fmt is not None:
        check_format(obj.pop(_FORMAT_KEY, None) if isinstance(obj, dict) else None, fmt, path)
    return _nan_for_null(obj) if null_as_nan else obj
