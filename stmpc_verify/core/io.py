"""Atomic file output: write to a temporary file in the target folder, then rename."""

from __future__ import annotations

import json
import math
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any, Literal

import numpy as np


def _publish(tmp: str, path: Path) -> None:
    """Give the temporary file the usual permissions (mkstemp makes it 0600), then rename."""
    um = os.umask(0)
    os.umask(um)
    os.chmod(tmp, 0o666 & ~um)
    os.replace(tmp, path)


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (no half-written file is ever visible)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        _publish(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def atomic_write_text(path: str | Path, text: str) -> Path:
    return atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path: str | Path, data: Any, **kw: Any) -> Path:
    return atomic_write_text(path, json.dumps(data, indent=2, sort_keys=False, **kw) + "\n")


def atomic_write_with(path: str | Path, writer: Callable[[Path], None]) -> Path:
    """Let ``writer(tmp_path)`` produce the file (e.g. ``savefig``, ``np.savez``), then rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=path.suffix)
    os.close(fd)
    try:
        writer(Path(tmp))
        _publish(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def to_jsonable(obj: Any, nonfinite: Literal["keep", "none", "string"] = "keep",
                str_keys: bool = False) -> Any:
    """Plain JSON data from nested dicts, lists, tuples, numpy arrays and numpy scalars.

    Parameters
    ----------
    obj : Any
        The data.
    nonfinite : {"keep", "none", "string"}
        What a non-finite float becomes: kept as it is, ``None``, or ``"inf"`` / ``"-inf"``
        (NaN becomes ``None`` then).
    str_keys : bool
        Turn every dictionary key into a string.

    Returns
    -------
    Any
    """
    if isinstance(obj, dict):
        return {(str(k) if str_keys else k): to_jsonable(v, nonfinite, str_keys)
                for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [to_jsonable(v, nonfinite, str_keys) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist(), nonfinite, str_keys)
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj) and nonfinite != "keep":
        if nonfinite == "none" or math.isnan(obj):
            return None
        return "inf" if obj > 0 else "-inf"
    return obj
