"""The designs' disk cache (loop/design_cache.py): a hit is the design bit for bit, without
python-control; a changed YAML, changed code or a broken file is designed again."""

from __future__ import annotations

import dataclasses
import subprocess
import sys

import numpy as np
import pytest

from pendulum_ros.loop import design_cache
from pendulum_ros.loop.design_cache import code_fingerprint, flatten
from pendulum_ros.loop.dynamic import dynamic_design
from pendulum_ros.loop.estimators import observer_design
from pendulum_ros.loop.lqr import lqr_design

DESIGNS = [
    (lqr_design, ()),
    (lqr_design, ("conservative",)),
    (observer_design, ("place",)),
    (observer_design, ("kalman",)),
    (dynamic_design, ()),
]


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    return tmp_path / "pendulum_ros"


def same(a, b) -> bool:
    fa, fb = flatten(a), flatten(b)
    return fa.keys() == fb.keys() and all(
        fa[k].dtype == fb[k].dtype and np.array_equal(fa[k], fb[k]) and fa[k].flags.c_contiguous for k in fa
    )


@pytest.mark.parametrize("design,args", DESIGNS, ids=[f"{d.__name__}-{'-'.join(a) or 'default'}" for d, a in DESIGNS])
def test_a_hit_is_the_design_bit_for_bit(cache, rig, design, args) -> None:
    first = design(rig, *args)
    files = sorted(cache.glob("design_*.npz"))
    assert len(files) == 1
    again = design(rig, *args)
    assert same(first, again)
    assert sorted(cache.glob("design_*.npz")) == files
    fresh = design.compute(rig, *args)  # what python-control gives, not through the cache
    assert all(np.array_equal(v, flatten(fresh)[k]) for k, v in flatten(first).items())


def test_a_node_process_that_hits_does_not_import_python_control(cache) -> None:
    code = (
        "import sys\n"
        "from pendulum_ros.params import load_system\n"
        "from pendulum_ros.loop.lqr import lqr_design\n"
        "from pendulum_ros.loop.estimators import observer_design\n"
        "from pendulum_ros.loop.dynamic import dynamic_design\n"
        "r = load_system('linear')\n"
        "print(lqr_design(r).K.tolist(), observer_design(r).kind, dynamic_design(r).C_phi.D)\n"
        "print('control' in sys.modules, 'scipy.signal' in sys.modules)\n"
    )
    runs = [subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120) for _ in "12"]
    assert [r.returncode for r in runs] == [0, 0], [r.stderr for r in runs]
    cold, warm = (r.stdout.splitlines() for r in runs)
    assert cold[0] == warm[0]
    assert cold[1] == "True True"  # the first one designed
    assert warm[1] == "False False"


def test_another_yaml_is_another_design(cache, linear_rig) -> None:
    heavier = dataclasses.replace(linear_rig, lqr=dataclasses.replace(linear_rig.lqr, R=4.0 * linear_rig.lqr.R))
    k, k_heavier = lqr_design(linear_rig).K, lqr_design(heavier).K
    assert len(list(cache.glob("design_lqr_design_*.npz"))) == 2
    assert not np.allclose(k, k_heavier)
    assert np.array_equal(k_heavier, lqr_design.compute(heavier).K)


def test_a_broken_file_is_designed_again(cache, rotary_rig) -> None:
    good = lqr_design(rotary_rig)
    (path,) = cache.glob("design_*.npz")
    path.write_bytes(b"not a zip file")
    assert same(lqr_design(rotary_rig), good)
    assert same(lqr_design(rotary_rig), good)  # and the file was written again
    np.load(path).close()


def test_a_failing_design_raises_and_stores_nothing(cache, linear_rig) -> None:
    with pytest.raises(ValueError, match="unknown weight set"):
        lqr_design(linear_rig, "heavy")
    with pytest.raises(ValueError, match="unknown observer kind"):
        observer_design(linear_rig, "ekf")
    assert not cache.exists() or not list(cache.glob("design_*"))


def test_no_writable_cache_still_designs(tmp_path, monkeypatch, rotary_rig) -> None:
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    monkeypatch.setenv("XDG_CACHE_HOME", str(blocker))  # its pendulum_ros/ cannot be made
    assert np.array_equal(lqr_design(rotary_rig).K, lqr_design.compute(rotary_rig).K)


def test_edited_design_code_changes_the_key(tmp_path, monkeypatch, linear_rig) -> None:
    for folder in ("loop", "plant"):
        (tmp_path / folder).mkdir()
    (tmp_path / "params.py").write_text("")
    source = tmp_path / "loop" / "lqr.py"
    source.write_text("K = 1\n")
    monkeypatch.setattr(design_cache, "_PACKAGE", tmp_path)
    code_fingerprint.cache_clear()
    try:
        before = design_cache.design_key("lqr_design", linear_rig, ())
        source.write_text("K = 2\n")
        code_fingerprint.cache_clear()
        after = design_cache.design_key("lqr_design", linear_rig, ())
    finally:
        monkeypatch.undo()
        code_fingerprint.cache_clear()
    assert before != after


def test_the_cache_keeps_the_files_used_last_and_prunes_the_rest(cache, monkeypatch, linear_rig) -> None:
    """Every edit of the code gives each design a new key: the folder keeps the ``KEEP`` files
    written or read last, so what old code stored does not pile up."""
    import os

    from pendulum_ros import cache as disk

    cache.mkdir(parents=True)
    paths = [cache / f"design_x_{i}.npz" for i in range(4)]
    for i, p in enumerate(paths):
        disk.save_arrays(p, a=np.arange(3.0) + i)
        os.utime(p, ns=(10**18 + i * 10**12, 10**18 + i * 10**12))  # oldest first, distinct times
    assert disk.load_arrays(paths[0])["a"][0] == 0.0  # a hit: used now
    gone = disk.prune(cache, keep=2)
    assert sorted(gone) == sorted(paths[1:3])
    assert sorted(cache.glob("*.npz")) == sorted([paths[0], paths[3]])
    # through the designs: with KEEP = 2, a third design's write leaves the two used last
    monkeypatch.setattr(disk, "KEEP", 2)
    for p in cache.glob("*.npz"):
        p.unlink()
    lqr_design(linear_rig)
    observer_design(linear_rig, "place")
    dynamic_design(linear_rig)
    left = sorted(p.name.split("_")[1] for p in cache.glob("design_*.npz"))
    assert len(left) == 2, left
    assert same(lqr_design(linear_rig), lqr_design.compute(linear_rig))  # pruned: designed again, the same
