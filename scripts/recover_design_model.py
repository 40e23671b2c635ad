#!/usr/bin/env python3
"""Recover the Coulomb-free design coefficients behind a printed upright linearization.

The thesis prints A, B of the upright linearization, (2.19) and (2.24), but the
coefficients it lists beside them do not all reproduce them (see docs/model.md).
The linearization map is

    A = 1/d [[-b, 0, -2 delta K1, K1 wn^2], [., ., ., .], [-K2 b, 0, -2 delta, wn^2], ...]
    B = 1/d [K, 0, K2 K, 0],   d = 1 - K1 K2,

so the coefficients follow from ratios of the printed entries; the two
redundant ratios (K2 twice, K1 twice) are a consistency check. Usage:

    python scripts/recover_design_model.py
"""

import math

PRINTED = {
    "linear (2.19)": dict(a00=-4.298, a02=0.00357, a03=0.7758, a20=-60.76, a22=-0.5904, a23=128.47, b0=6.541, b2=92.45),
    "rotary (2.24)": dict(
        a00=-3.595, a02=-0.01497, a03=2.765, a20=-6.257, a22=-0.4461, a23=82.429, b0=115.28, b2=200.66
    ),
}

for name, p in PRINTED.items():
    k2_a, k2_b = p["a20"] / p["a00"], p["b2"] / p["b0"]
    k1_a, k1_b = abs(p["a02"] / p["a22"]), p["a03"] / p["a23"]
    K2, K1 = (k2_a + k2_b) / 2, k1_b
    d = 1 - K1 * K2
    print(
        f"{name}: K2 = {k2_a:.5f} | {k2_b:.5f}, K1 = {k1_a:.5f} | {k1_b:.5f} "
        f"(A[0,2] sign {'+' if p['a02'] > 0 else '-'})"
    )
    print(
        f"  K = {p['b0'] * d:.4f}  K1 = {K1:.5f}  K2 = {K2:.4f}  b = {-p['a00'] * d:.4f}  "
        f"delta = {-p['a22'] * d / 2:.4f}  omega_n = {math.sqrt(p['a23'] * d):.4f}"
    )
