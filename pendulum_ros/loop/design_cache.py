"""Designs computed once per rig YAML and package version, then read from the disk cache.

The LQ gain, the linear observers and the dynamic controller's discretization come from
python-control and scipy.signal, whose imports take ~2.4 s of CPU here: more than the rest of
a node process's start-up. Every node process and every tool designs from the same YAML, so
the result is kept (``pendulum_ros/cache.py``): a controller node started while the pendulum
is up (a swap) or a graph started again reads it, without importing either.

The key is a hash of the design's name, its arguments, the whole rig (every field, floats
exactly), the package's own design code (the source of ``plant/``, ``loop/`` and
``params.py``, so an edited checkout never reads an old design) and the versions of numpy,
scipy and python-control. Only arrays are stored (no pickles). What a design returns is the
same object on a hit and on a miss: every array C-contiguous, as ``np.load`` gives it, so
that a graph that read its gains and a core run that designed them compute bit for bit alike.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import typing
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

import numpy as np

from ..cache import cache_dir, content_key, load_arrays, save_arrays

#: Bumped when what is stored changes: old cache files are not read.
DESIGN_CACHE_VERSION = 1

_PACKAGE = Path(__file__).resolve().parent.parent
_SOURCES = ("plant", "loop", "params.py")

T = TypeVar("T")


@functools.cache
def code_fingerprint() -> str:
    """Hash of the design code's source and of the numeric packages' versions."""
    from importlib import metadata

    h = hashlib.sha256()
    for entry in _SOURCES:
        root = _PACKAGE / entry
        for path in sorted(root.rglob("*.py")) if root.is_dir() else [root]:
            h.update(str(path.relative_to(_PACKAGE)).encode())
            h.update(path.read_bytes())
    for dist in ("numpy", "scipy", "control"):
        try:
            h.update(f"{dist}={metadata.version(dist)}".encode())
        except metadata.PackageNotFoundError:
            h.update(f"{dist}=none".encode())
    return h.hexdigest()


def design_key(name: str, rig, args: tuple) -> str:
    return content_key(
        {
            "v": DESIGN_CACHE_VERSION,
            "design": name,
            "args": list(args),
            "rig": dataclasses.asdict(rig),
            "code": code_fingerprint(),
        }
    )


def flatten(obj, prefix: str = "") -> dict[str, np.ndarray]:
    """The fields of a (nested) dataclass as arrays named ``field`` or ``outer.inner``."""
    out: dict[str, np.ndarray] = {}
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if dataclasses.is_dataclass(value):
            out.update(flatten(value, f"{prefix}{f.name}."))
        else:
            out[prefix + f.name] = np.asarray(value)
    return out


def unflatten(cls: type[T], arrays: dict[str, np.ndarray], prefix: str = "") -> T:
    """The dataclass ``cls`` back from :func:`flatten`'s arrays (KeyError if one is missing)."""
    hints = typing.get_type_hints(cls)
    values = {}
    for f in dataclasses.fields(cls):
        hint = hints[f.name]
        if dataclasses.is_dataclass(hint):
            values[f.name] = unflatten(hint, arrays, f"{prefix}{f.name}.")
        elif hint is str:
            values[f.name] = str(arrays[prefix + f.name])
        elif hint is float:
            values[f.name] = float(arrays[prefix + f.name])
        else:
            values[f.name] = np.ascontiguousarray(arrays[prefix + f.name])
    return cls(**values)


def cached_design(cls: type[T]) -> Callable[[Callable[..., T]], Callable[..., T]]:
    """Decorator for ``design(rig, *args) -> cls``: read from the cache, else designed and stored.

    An exception of the design (a bad weight set, no solution) is raised as ever and nothing is
    stored. The undecorated design is ``.compute``.
    """

    def wrap(design: Callable[..., T]) -> Callable[..., T]:
        @functools.wraps(design)
        def cached(rig, *args, **kwargs):
            key = design_key(design.__name__, rig, (*args, sorted(kwargs.items())))
            path = cache_dir() / f"design_{design.__name__}_{key}.npz"
            arrays = load_arrays(path)
            if arrays is not None:
                try:
                    return unflatten(cls, arrays)
                except (KeyError, ValueError, TypeError):
                    pass  # an unreadable entry: design again and overwrite it
            arrays = flatten(design(rig, *args, **kwargs))
            save_arrays(path, **arrays)
            return unflatten(cls, arrays)

        cached.compute = design  # type: ignore[attr-defined]
        return cached

    return wrap
