"""Compiled kernels of the balance controllers' fast path: the double loop of 4.2, one sample each.

:class:`~pendulum_ros.loop.dynamic.DynamicController` keeps the states of its three discrete
blocks (prefilter F, outer C_x, inner C_phi) in one vector ``z = [z_F, z_x, z_phi]`` and its
coefficients, computed at configure time, in one vector (:func:`dynamic_vector`); a sample is one
call of :func:`dynamic_compute`, :func:`dynamic_reset` or :func:`dynamic_track` (no allocation in
Python, two array arguments).

Arithmetic
    numba without ``fastmath``: IEEE double operations in the written order. The products are
    plain loops in index order (numpy's BLAS products use FMA in a CPU-dependent order, so the
    numpy formulation agrees only to rounding: ``test_loop_kernels.py``). :func:`wrap_upright` is
    the operations of :func:`~pendulum_ros.plant.model.wrap_upright` (numba's float ``%`` is
    Python's), bit for bit.

Coefficient vector (:func:`dynamic_vector`)
    header ``[n_F, n_x, n_phi, input limit, C_phi . C_phi, steady_ok]``, then for F, C_x, C_phi in
    turn ``A`` (row major), ``B``, ``C``, ``D``, then the prefilter's steady-state map
    ``(I - A_F)^-1 B_F`` and the catch initialization ``init_gain`` ((n_x + n_phi) x 4, row major).

Compilation and its cache
    As :mod:`pendulum_ros.plant.kernels`: one explicit signature per kernel (compiled or loaded at
    import), ``cache=True`` beside this file, in memory without a writable cache folder. A kernel
    here calls only kernels of this file (numba re-checks only the calling function's file).
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from ..plant.kernels import compiled

Array = npt.NDArray[np.float64]

_F8 = "float64"
_VEC = "float64[::1]"
_HEADER = 6


def dynamic_vector(blocks, steady: Array | None, init_gain: Array, limit: float) -> Array:
    """The coefficient vector of the dynamic-controller kernels (layout: module docstring).

    ``blocks`` are the discrete F, C_x, C_phi (``DiscreteSS``: A, B, C, D); ``steady`` is
    ``(I - A_F)^-1 B_F`` or None if ``I - A_F`` is singular (a reset then keeps z_F).
    """
    f, cx, cphi = blocks
    c = np.asarray(cphi.C, dtype=np.float64)
    parts = [np.array([len(f.B), len(cx.B), len(cphi.B), limit, float(c @ c), 0.0 if steady is None else 1.0])]
    for b in blocks:
        parts += [np.ravel(np.asarray(b.A, dtype=np.float64)), np.asarray(b.B, dtype=np.float64)]
        parts += [np.asarray(b.C, dtype=np.float64), np.array([b.D], dtype=np.float64)]
    parts += [np.zeros(len(f.B)) if steady is None else np.asarray(steady, dtype=np.float64)]
    parts += [np.ravel(np.asarray(init_gain, dtype=np.float64))]
    return np.ascontiguousarray(np.concatenate(parts))


@compiled(f"{_F8}({_F8})")
def wrap_upright(phi: float) -> float:
    """phi - pi wrapped to [-pi, pi): the operations of ``plant.model.wrap_upright``."""
    return (phi - math.pi + math.pi) % (2.0 * math.pi) - math.pi


@compiled(f"int64({_VEC}, int64)")
def _block_offset(cv: Array, which: int) -> int:
    """Offset in ``cv`` of block ``which`` (0 F, 1 C_x, 2 C_phi; 3: the steady-state map)."""
    o = _HEADER
    for i in range(which):
        n = int(cv[i])
        o += n * n + 2 * n + 1
    return o


@compiled(f"{_F8}({_VEC}, int64, {_VEC}, int64, int64, {_F8})")
def _output(z: Array, zo: int, cv: Array, o: int, n: int, e: float) -> float:
    """y = C z + D e of the block at ``cv[o:]`` with state ``z[zo:zo + n]``."""
    c = o + n * n + n
    if n == 0:  # a static gain
        return cv[c] * e
    s = cv[c] * z[zo]
    for j in range(1, n):
        s += cv[c + j] * z[zo + j]
    return s + cv[c + n] * e


@compiled(f"void({_VEC}, int64, {_VEC}, int64, int64, {_F8})")
def _advance(z: Array, zo: int, cv: Array, o: int, n: int, e: float) -> None:
    """z = A z + B e in place for the block at ``cv[o:]`` with state ``z[zo:zo + n]``."""
    old = np.empty(n)
    for j in range(n):
        old[j] = z[zo + j]
    b = o + n * n
    for i in range(n):
        s = cv[o + i * n] * old[0]
        for j in range(1, n):
            s += cv[o + i * n + j] * old[j]
        z[zo + i] = s + cv[b + i] * e


@compiled(f"void({_VEC}, {_VEC}, {_F8}, {_F8}, {_F8}, {_F8})")
def _initialize(z: Array, cv: Array, pd: float, dp: float, phid: float, dphi: float) -> None:
    """[z_x, z_phi] = init_gain [p', p - r_f, phi', wrap(phi - pi)] (the catch initialization)."""
    nf, nc = int(cv[0]), int(cv[1]) + int(cv[2])
    g = _block_offset(cv, 3) + nf
    for i in range(nc):
        k = g + 4 * i
        z[nf + i] = cv[k] * pd + cv[k + 1] * dp + cv[k + 2] * phid + cv[k + 3] * dphi


@compiled(f"{_F8}({_VEC}, {_VEC}, {_F8}, {_F8}, {_F8})")
def dynamic_compute(z: Array, cv: Array, p: float, phi: float, r: float) -> float:
    """One sample of the double loop: u, with C_phi re-conditioned on the limit, then all blocks advance.

    r_f = F(r); e_x = r_f - p; w = C_x(e_x); e_phi = w - wrap(phi - pi); u = C_phi(e_phi); if
    |u| > limit: u = +-limit and z_phi = C_phi^T (u - D_phi e_phi) / (C_phi C_phi^T).
    """
    nf, nx, nphi, limit, nrm = int(cv[0]), int(cv[1]), int(cv[2]), cv[3], cv[4]
    of, ox, ophi = _block_offset(cv, 0), _block_offset(cv, 1), _block_offset(cv, 2)
    zx, zphi = nf, nf + nx
    r_f = _output(z, 0, cv, of, nf, r)
    e_x = r_f - p
    w = _output(z, zx, cv, ox, nx, e_x)
    e_phi = w - wrap_upright(phi)
    u = _output(z, zphi, cv, ophi, nphi, e_phi)
    if abs(u) > limit:
        u = limit if u > 0 else -limit
        c = ophi + nphi * nphi + nphi
        if nrm > 0:
            g = (u - cv[c + nphi] * e_phi) / nrm
            for j in range(nphi):
                z[zphi + j] = cv[c + j] * g
        else:
            for j in range(nphi):
                z[zphi + j] = 0.0
    _advance(z, 0, cv, of, nf, r)
    _advance(z, zx, cv, ox, nx, e_x)
    _advance(z, zphi, cv, ophi, nphi, e_phi)
    return u


@compiled(f"void({_VEC}, {_VEC}, {_F8}, {_F8}, {_F8}, {_F8})")
def dynamic_reset(z: Array, cv: Array, pd: float, p: float, phid: float, phi: float) -> None:
    """Start at the catch: z_F = (I - A_F)^-1 B_F p (kept if singular), [z_x, z_phi] from init_gain."""
    nf = int(cv[0])
    if cv[5] != 0.0:
        s = _block_offset(cv, 3)
        for i in range(nf):
            z[i] = cv[s + i] * p
    _initialize(z, cv, pd, p - p, phid, wrap_upright(phi))


@compiled(f"void({_VEC}, {_VEC}, {_F8}, {_F8}, {_F8}, {_F8}, {_F8}, {_F8})")
def dynamic_track(
    z: Array, cv: Array, u_applied: float, pd: float, p: float, phid: float, phi: float, r: float
) -> None:
    """Follow the applied u for one sample: states as at a catch, C_phi's corrected by the least-norm
    amount that makes its output u_applied, then all blocks advance."""
    nf, nx, nphi, nrm = int(cv[0]), int(cv[1]), int(cv[2]), cv[4]
    of, ox, ophi = _block_offset(cv, 0), _block_offset(cv, 1), _block_offset(cv, 2)
    zx, zphi = nf, nf + nx
    r_f = _output(z, 0, cv, of, nf, r)
    e_x = r_f - p
    dphi = wrap_upright(phi)
    _initialize(z, cv, pd, p - r_f, phid, dphi)
    w = _output(z, zx, cv, ox, nx, e_x)
    e_phi = w - dphi
    g = (u_applied - _output(z, zphi, cv, ophi, nphi, e_phi)) / nrm
    c = ophi + nphi * nphi + nphi
    for j in range(nphi):
        z[zphi + j] = z[zphi + j] + cv[c + j] * g
    _advance(z, 0, cv, of, nf, r)
    _advance(z, zx, cv, ox, nx, e_x)
    _advance(z, zphi, cv, ophi, nphi, e_phi)
