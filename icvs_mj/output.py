"""Shared output plumbing, one of each: the atomic writer, the strict-JSON sanitiser and writer, the
versions collector and the number formatter every table uses."""

from __future__ import annotations

import json
import math
import os
import platform
import secrets
from pathlib import Path
from typing import Any

import numpy as np


def json_safe(o: Any) -> Any:
    """Plain JSON values for strict JSON: non-finite floats (numpy's too) become None, numpy scalars and
    arrays Python numbers and lists, tuples lists, keys strings; anything else its ``str``."""
    if isinstance(o, bool) or o is None or isinstance(o, str | int):
        return o
    if isinstance(o, float):
        return o if math.isfinite(o) else None
    if isinstance(o, np.generic):
        return json_safe(o.item())
    if isinstance(o, dict):
        return {str(k): json_safe(v) for k, v in o.items()}
    if isinstance(o, list | tuple | np.ndarray):
        return [json_safe(v) for v in o]
    return str(o)


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` through a uniquely named temporary file in the same folder and
    ``os.replace``, so a reader (or a second process sharing the folder) never sees a partial file."""
    path = Path(path)
    # open(..., "xb") rather than mkstemp: the file gets the usual umask permissions, not 0600
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")
    try:
        with open(tmp, "xb") as fh:
            fh.write(data)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """``atomic_write_bytes`` of UTF-8 text."""
    atomic_write_bytes(path, text.encode("utf-8"))


def write_json(path: str | os.PathLike, data: Any) -> None:
    """Strict JSON (no NaN/Infinity: non-finite numbers become null), written atomically."""
    atomic_write_text(path, json.dumps(json_safe(data), indent=2, allow_nan=False))


def versions() -> dict[str, str]:
    """Versions of what produced a result (recorded in metrics.json and the bench)."""
    import mujoco
    import numba
    import scipy

    from icvs_mj import __version__

    return {"icvs_mj": __version__, "mujoco": mujoco.__version__, "numpy": np.__version__,
            "scipy": scipy.__version__, "numba": numba.__version__, "python": platform.python_version()}


def fmt(v: Any, digits: int = 6, *, words: bool = False) -> str:
    """One number formatter for every table: ``digits`` significant digits, "n/a" for None and non-finite
    values, lists in brackets; with ``words`` booleans read yes/no and large numbers go to exponent form."""
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "n/a"
    if isinstance(v, bool | np.bool_):
        return ("yes" if v else "no") if words else str(bool(v))
    if isinstance(v, float | np.floating):
        return f"{v:.3e}" if words and abs(v) >= 1e4 else f"{v:.{digits}g}"
    if isinstance(v, list | tuple):
        return "[" + ", ".join(fmt(x, digits, words=words) for x in v) + "]"
    return str(v)
