"""The design report: everything computed from a rig YAML, as one JSON-ready dict."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..loop.dynamic import dynamic_design
from ..loop.estimators import observer_design
from ..loop.lqr import lqr_design
from ..params import RigParams
from ..plant.model import design_linearization, downward_resonance, linearize, transfer_functions


def complex_pairs(values: Any) -> list[list[float]]:
    """Complex numbers as ``[re, im]`` pairs, sorted by real part then imaginary part."""
    vals = sorted((complex(v) for v in np.atleast_1d(values)), key=lambda z: (round(z.real, 9), z.imag))
    return [[float(z.real), float(z.imag)] for z in vals]


def _matrix(M: np.ndarray) -> list[list[float]]:
    return [[float(v) for v in row] for row in np.atleast_2d(M)]


def design_report(rig: RigParams) -> dict[str, Any]:
    """Upright linearization (2.19)/(2.24), poles, zeros and transfer functions.

    Keys: ``A, B, C, D`` (state [p', p, phi', phi], y = [phi, p]), ``poles``,
    ``zeros_phi``, ``zeros_x`` ([re, im] pairs), ``tf_phi``, ``tf_x``
    (``{"num", "den"}`` highest power first), ``downward`` (A, B, poles at phi = 0).
    """
    lin = design_linearization(rig)
    p_phi, p_x = transfer_functions(lin)
    down = linearize(rig.design_model, 0.0)
    return {
        "system": rig.system,
        "source": rig.source,
        "design_model_source": rig.design_model_source,
        "state": ["p_dot", "p", "phi_dot", "phi"],
        "outputs": ["phi", "p"],
        "A": _matrix(lin.A),
        "B": _matrix(lin.B),
        "C": _matrix(lin.C),
        "D": _matrix(lin.D),
        "poles": complex_pairs(np.linalg.eigvals(lin.A)),
        "zeros_phi": complex_pairs(p_phi.zeros()),
        "zeros_x": complex_pairs(p_x.zeros()),
        "tf_phi": {"num": list(p_phi.num), "den": list(p_phi.den)},
        "tf_x": {"num": list(p_x.num), "den": list(p_x.den)},
        "downward": {
            "A": _matrix(down.A),
            "B": _matrix(down.B),
            "poles": complex_pairs(np.linalg.eigvals(down.A)),
        },
        **control_report(rig),
    }


def control_report(rig: RigParams) -> dict[str, Any]:
    """Gains and poles of chapter 4 (4.1.1, 4.1.2, 4.2) and the sine resonance (3.7)."""
    std, cons = lqr_design(rig, "standard"), lqr_design(rig, "conservative")
    place, kalman = observer_design(rig, "place"), observer_design(rig, "kalman")
    dyn = dynamic_design(rig)
    return {
        "lqr": {
            "state": ["p_dot", "p", "phi_dot", "phi - pi", "x_I"],
            "K": [float(v) for v in std.K[0]],
            "closed_loop_poles": complex_pairs(std.E),
            "conservative": {"K": [float(v) for v in cons.K[0]], "closed_loop_poles": complex_pairs(cons.E)},
        },
        "estimator": {
            "outputs": ["phi - pi", "p"],
            "place": {"L": _matrix(place.L), "poles": complex_pairs(place.poles)},
            "kalman": {"L": _matrix(kalman.L), "poles": complex_pairs(kalman.poles)},
        },
        "dynamic": {"closed_loop_poles": complex_pairs(dyn.closed_loop_poles), "discretization": "bilinear (Tustin)"},
        "swingup": {"downward_resonance": downward_resonance(rig), "sine_frequency": rig.swingup.sine_frequency},
    }


def _fmt_poly(coeffs: list[float]) -> str:
    n = len(coeffs) - 1
    terms = []
    for i, c in enumerate(coeffs):
        if c == 0:
            continue
        k = n - i
        mag = f"{abs(c):.4g}"
        var = "" if k == 0 else ("s" if k == 1 else f"s^{k}")
        if var and mag == "1":
            mag = ""
        sign = "-" if c < 0 else "+"
        terms.append((sign, f"{mag}{' ' if mag and var else ''}{var}"))
    if not terms:
        return "0"
    first_sign, first = terms[0]
    out = ("-" if first_sign == "-" else "") + first
    for sign, t in terms[1:]:
        out += f" {sign} {t}"
    return out


def _fmt_complex(pairs: list[list[float]]) -> str:
    items = []
    for re, im in pairs:
        items.append(f"{re:.4f}" if abs(im) < 1e-9 else f"{re:.4f}{'+' if im > 0 else '-'}{abs(im):.4f}i")
    return "{" + ", ".join(items) + "}"


def format_report(rep: dict[str, Any]) -> str:
    """The report as text a person reads (the sections of the dict, in thesis notation)."""
    pos = "x" if rep["system"] == "linear" else "theta"
    lines = [
        f"pendulum_ros design report: {rep['system']} rig ({rep['source']})",
        f"design coefficients: {rep['design_model_source']}",
        f"state [{pos}_dot, {pos}, phi_dot, phi], outputs y = [phi, {pos}], upright linearization:",
    ]

    def mat(name: str, M: list[list[float]]) -> None:
        lines.append(f"{name} =")
        for row in M:
            lines.append("    [" + "  ".join(f"{v:10.5g}" for v in row) + "]")

    mat("A", rep["A"])
    mat("B", rep["B"])
    mat("C", rep["C"])
    mat("D", rep["D"])
    lines.append(f"poles    = {_fmt_complex(rep['poles'])}")
    lines.append(f"zeros of P_phi = {_fmt_complex(rep['zeros_phi'])}")
    lines.append(f"zeros of P_{pos} = {_fmt_complex(rep['zeros_x'])}")
    lines.append(f"P_phi(s) = ({_fmt_poly(rep['tf_phi']['num'])}) / ({_fmt_poly(rep['tf_phi']['den'])})")
    lines.append(f"P_{pos}(s) = ({_fmt_poly(rep['tf_x']['num'])}) / ({_fmt_poly(rep['tf_x']['den'])})")
    lines.append(f"downward poles = {_fmt_complex(rep['downward']['poles'])}")
    for key in ("lqr", "estimator", "dynamic", "swingup"):
        if key in rep:
            lines.extend(_format_section(key, rep[key]))
    return "\n".join(lines)


def _format_section(name: str, sec: Any, indent: str = "") -> list[str]:
    out = []
    if isinstance(sec, dict):
        out.append(f"{indent}{name}:")
        for k, v in sec.items():
            out.extend(_format_section(k, v, indent + "  "))
    else:
        if isinstance(sec, list) and sec and isinstance(sec[0], list) and len(sec[0]) == 2 and name.endswith("poles"):
            text = _fmt_complex(sec)
        elif isinstance(sec, list) and all(isinstance(v, str) for v in sec):
            text = "[" + ", ".join(sec) + "]"
        elif isinstance(sec, list):
            text = str(np.array(sec, dtype=float).round(4).tolist())
        elif isinstance(sec, float):
            text = f"{sec:.6g}"
        else:
            text = str(sec)
        out.append(f"{indent}{name}: {text}")
    return out


__all__ = ["design_report", "control_report", "format_report", "complex_pairs"]
