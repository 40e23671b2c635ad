"""The package's disk cache, ``$XDG_CACHE_HOME/pendulum_ros`` (else ``~/.cache/pendulum_ros``).

What is kept there is a pure function of the rig YAML (and, for the designs, of the package's
code): the optimal law's plans (``plant/planner.py``) and the controller and observer designs
(``loop/design_cache.py``). One ``.npz`` per key; a file is written under a temporary name and renamed,
so a reader never sees half of one, and a file that cannot be read is computed again. The
folder keeps the ``KEEP`` files used last (a hit marks its file used): each edit of the package's
code gives every design a new key, and what the old code stored is never read again.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import numpy as np

#: The cache files kept after a write: the most recently used (written or read) ones
KEEP = 256


def cache_dir() -> Path:
    """``$XDG_CACHE_HOME/pendulum_ros`` or ``~/.cache/pendulum_ros``."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "pendulum_ros"


def _plain(value):
    """What JSON cannot encode by itself: arrays as (exact) lists of floats, numpy scalars."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"cannot key a cache entry on {type(value).__name__}")


def content_key(doc: dict) -> str:
    """A cache file's key: a hash of ``doc`` as sorted JSON, floats exactly."""
    blob = json.dumps(doc, sort_keys=True, default=_plain)
    return hashlib.sha256(blob.encode()).hexdigest()[:24]


def save_arrays(path: Path, **arrays) -> None:
    """Write ``arrays`` to ``path`` (an ``.npz``) atomically; a cache that cannot be written
    (read-only home, full disk) is no error, the next run computes again."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".tmp{os.getpid()}.npz")
        np.savez(tmp, **arrays)
        os.replace(tmp, path)
        prune(path.parent)
    except OSError:
        pass


def prune(folder: Path, keep: int | None = None) -> list[Path]:
    """Delete all but the ``keep`` (default ``KEEP``) most recently used ``.npz`` files of
    ``folder``; the files deleted. One that vanishes meanwhile (another process pruned) is no error."""
    keep = KEEP if keep is None else keep
    files = []
    for f in folder.glob("*.npz"):
        if ".tmp" in f.name:  # another process's write in progress
            continue
        try:
            files.append((f.stat().st_mtime_ns, f))
        except OSError:
            continue
    files.sort(reverse=True)
    gone = []
    for _, f in files[keep:]:
        try:
            f.unlink()
            gone.append(f)
        except OSError:
            continue
    return gone


def load_arrays(path: Path) -> dict[str, np.ndarray] | None:
    """The arrays of ``path``, or None when it is missing or unreadable (no pickles are loaded)."""
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k].copy() for k in z.files}
    except (OSError, KeyError, ValueError, EOFError):
        return None
    try:
        os.utime(path)  # used now: kept by prune
    except OSError:
        pass
    return arrays
