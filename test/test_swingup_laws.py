"""Signs of the swing-up laws against the energy derivative (3.2)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pendulum_ros.loop.swingup import EnergyTargetSwingUp, Interception, make_law
from pendulum_ros.plant.model import accelerations, pendulum_energy


def energy_rate(rig, x, u: float) -> float:
    """dE/dt of the normalized energy (3.1) along the frictionless model."""
    from dataclasses import replace

    c = replace(rig.model, b=0.0, mu=0.0, mu_p=0.0, delta=0.0)
    _pdd, phidd = accelerations(x[0], x[2], x[3], u, c)
    return x[2] * phidd + c.omega_n**2 * math.sin(x[3]) * x[2]


STATES = [(0.0, 0.0, phid, phi) for phi in np.linspace(-3.0, 3.0, 13) for phid in (-4.0, -1.0, 1.0, 4.0)]


@pytest.mark.parametrize("law", ["energy", "energy_target"])
def test_energy_laws_pump_energy_below_the_target(rig, law) -> None:
    pump = make_law(rig, law)
    for x in STATES:
        if abs(math.cos(x[3])) < 0.05:
            continue
        E = pendulum_energy(x[2], x[3], rig.model.omega_n)
        if E > -5.0:
            continue
        u = pump(0.0, x)
        assert energy_rate(rig, x, u) > energy_rate(rig, x, 0.0), (x, u)


def test_energy_target_removes_energy_above_and_coasts_at_the_target(rig) -> None:
    s = rig.swingup
    law = EnergyTargetSwingUp(0.3, rig.model.omega_n, s.energy_target_overshoot, s.energy_target_hysteresis)
    wn = rig.model.omega_n
    fast = (0.0, 0.0, math.sqrt(2 * (s.energy_target_overshoot + 3 * s.energy_target_hysteresis + 2 * wn**2)), 0.3)
    u = law(0.0, fast)
    assert law.direction == -1.0
    assert energy_rate(rig, fast, u) < energy_rate(rig, fast, 0.0)
    # falling back into the band: keeps removing until E0, then coasts (u = 0)
    at_target = (0.0, 0.0, math.sqrt(2 * (s.energy_target_overshoot - 0.1 + 2 * wn**2)), 0.0)
    assert law(0.0, at_target) == 0.0 and law.direction == 0.0


def test_printed_3_4_sign_would_remove_energy(rig) -> None:
    """The printed (3.4), u = -u_max sgn((E - E0) phi' cos phi), brakes a pendulum below the target."""
    x = (0.0, 0.0, 2.0, 0.5)
    E = pendulum_energy(x[2], x[3], rig.model.omega_n)
    E0 = rig.swingup.energy_target_overshoot
    printed = -0.3 * np.sign((E - E0) * x[2] * math.cos(x[3]))
    assert energy_rate(rig, x, printed) < energy_rate(rig, x, 0.0)
    assert energy_rate(rig, x, make_law(rig, "energy_target")(0.0, x)) > energy_rate(rig, x, 0.0)


def test_zero_speed_and_zero_angle_laws(rig) -> None:
    zs, za = make_law(rig, "zero_speed"), make_law(rig, "zero_angle")
    assert zs(0.0, (0, 0, 2.0, 0.3)) == -rig.swingup.zero_speed_u_max
    assert zs(0.0, (0, 0, -2.0, 0.3)) == rig.swingup.zero_speed_u_max
    assert za(0.0, (0, 0, 0.0, 0.3)) == -rig.swingup.zero_angle_u_max
    assert za(0.0, (0, 0, 0.0, 2 * math.pi - 0.3)) == rig.swingup.zero_angle_u_max  # wrapped
    # zero-speed pumps below the horizontal and brakes above it (3.4.2)
    low, high = (0, 0, 2.0, 0.5), (0, 0, 2.0, 2.5)
    assert energy_rate(rig, low, zs(0.0, low)) > energy_rate(rig, low, 0.0)
    assert energy_rate(rig, high, zs(0.0, high)) < energy_rate(rig, high, 0.0)


def test_sine_law_frequency_from_the_model_resonance(rig) -> None:
    from pendulum_ros.plant.model import downward_resonance

    law = make_law(rig, "sine")
    assert rig.swingup.sine_use_resonance
    assert law.frequency == pytest.approx(downward_resonance(rig))
    printed = make_law(rig, "sine", frequency=rig.swingup.sine_frequency)
    law.reset(2.0)
    assert law(2.0, (0, 0, 0, 0)) == pytest.approx(
        rig.swingup.sine_amplitude * math.sin(rig.swingup.sine_phase), abs=1e-12
    )
    assert printed.frequency == rig.swingup.sine_frequency


def test_soft_interception_blend_is_3_10(rig) -> None:
    """``Interception.blend`` against the closed form of (3.10) with the thesis's regions
    (outer pi/6, inner pi/12): u = (1 - alpha) u_swing + alpha u_c, alpha = 2 - 12 d / pi."""
    ic = Interception.from_rig(rig, "soft")
    assert (ic.soft_outer, ic.soft_inner) == pytest.approx((math.pi / 6, math.pi / 12))
    u_s, u_c = 0.7, -0.4
    for d in np.linspace(math.pi / 12, math.pi / 6, 7):
        for phi in (math.pi + d, math.pi - d, 3 * math.pi + d):  # either side, a turn later
            expected = (12 * d / math.pi - 1) * u_s + (2 - 12 * d / math.pi) * u_c
            assert ic.blend(phi, u_s, u_c) == pytest.approx(expected, abs=1e-12), (d, phi)
    assert ic.blend(math.pi + 0.1, u_s, u_c) == u_c  # inside pi/12: the controller alone
    assert ic.blend(math.pi + 0.6, u_s, u_c) == u_s and ic.blend(0.0, u_s, u_c) == u_s  # outside pi/6: swing-up
    hard = Interception.from_rig(rig, "hard")
    assert hard.blend(math.pi + 0.5, u_s, u_c) == u_c and hard.blend(math.pi + 0.53, u_s, u_c) == u_s
    with pytest.raises(ValueError, match="unknown interception 'medium'; expected 'hard' or 'soft'"):
        Interception.from_rig(rig, "medium")
