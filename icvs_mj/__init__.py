"""icvs_mj: safe formation control of intelligent and connected vehicle swarms.

The generalized Udwadia-Kalaba controller of Guk et al. (APF guidance, heading constraint, arctanh
distance barrier, adaptive robust term; LQR comparison) on two plants: the paper's analytic reduced model
and MuJoCo contact physics.
"""

import functools

__version__ = "0.1.0"


@functools.cache
def source_hash(compiled_only: bool = False) -> str:
    """sha256 of this package's source files (all of them, or only those that define numba kernels)."""
    import hashlib
    from pathlib import Path

    h = hashlib.sha256()
    root = Path(__file__).resolve().parent
    for path in sorted(root.rglob("*.py")):
        text = path.read_bytes()
        if compiled_only and b"@njit" not in text:
            continue
        h.update(path.relative_to(root).as_posix().encode())
        h.update(text)
    return h.hexdigest()


def _numba_cache_dir() -> None:
    """Key numba's on-disk cache by a hash of the source of every module that defines numba kernels.

    numba invalidates a cached function only when its *own* file changes, not when a function it calls from
    another module does, so an edit or an upgrade could otherwise run stale compiled code.  A directory per
    source hash makes every cached kernel consistent with the code beside it.  A NUMBA_CACHE_DIR set by the
    user is respected.
    """
    import os
    from pathlib import Path

    if os.environ.get("NUMBA_CACHE_DIR"):
        return
    digest = source_hash(compiled_only=True)
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "icvs_mj"
    folder = base / f"numba-{digest[:16]}"
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:  # read-only home: numba falls back to its own locations
        return
    os.environ["NUMBA_CACHE_DIR"] = str(folder)
    import numba

    numba.config.CACHE_DIR = str(folder)


_numba_cache_dir()

from icvs_mj.control.controller import Command, Controller  # noqa: E402
from icvs_mj.errors import ICVSError, ScenarioError  # noqa: E402
from icvs_mj.result import Event, RunResult  # noqa: E402
from icvs_mj.scenario import Scenario  # noqa: E402

__all__ = ["Command", "Controller", "Event", "ICVSError", "RunResult", "Scenario", "ScenarioError",
           "__version__"]
