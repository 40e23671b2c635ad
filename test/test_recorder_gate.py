"""The lockstep recorder gate (core rule ``loop.driver.RecorderGate``): a driver never outruns
its recorder by more than ``max_lag`` samples, and never waits forever for a silent one."""

from __future__ import annotations

import pytest

from pendulum_ros.loop.driver import RecorderGate

MS = 1_000_000  # 1 ms sample period in ns


def test_no_gate_never_holds() -> None:
    g = RecorderGate(0, 0.001, 1.0)
    assert all(g.may_publish(k * MS, 0.0) for k in range(5000))
    assert g.waits == 0 and g.describe() == ""


def test_the_first_sample_waits_for_the_recorders_first_report() -> None:
    g = RecorderGate(10, 0.001, 5.0)
    assert not g.may_publish(0, 0.0)
    assert not g.may_publish(0, 1.0)
    g.progress(0, 1.5)  # ready, nothing written yet
    assert g.may_publish(0, 1.5)
    assert g.waits == 1 and g.waited == pytest.approx(1.5)


def test_a_sample_waits_while_the_recorder_is_more_than_max_lag_behind() -> None:
    g = RecorderGate(10, 0.001, 5.0)
    g.progress(0, 0.0)
    assert all(g.may_publish(k * MS, 0.0) for k in range(11))  # samples 0..10: at most 10 ahead
    assert not g.may_publish(11 * MS, 0.1)
    g.progress(1 * MS, 0.2)
    assert g.may_publish(11 * MS, 0.2) and not g.may_publish(12 * MS, 0.2)
    g.progress(0, 0.3)  # an older report never moves it back
    assert g.written_ns == 1 * MS


def test_a_silent_recorder_opens_the_gate_for_good_after_the_timeout() -> None:
    g = RecorderGate(10, 0.001, 2.0)
    g.progress(0, 0.0)
    assert not g.may_publish(20 * MS, 1.0)
    assert not g.may_publish(20 * MS, 2.9)  # silent 2.9 s, but waiting only 1.9 s
    g.progress(0, 3.0)  # alive (a heartbeat), still behind: keep waiting
    assert not g.may_publish(20 * MS, 4.9)
    assert g.may_publish(20 * MS, 5.1) and g.gave_up and not g.active
    assert g.may_publish(10_000 * MS, 5.2)  # never waits again in this run
    assert "stopped waiting" in g.describe()


@pytest.mark.parametrize("max_lag", [0, 10])
def test_sample_0_waits_for_a_recorder_in_the_graph_gate_or_none(max_lag) -> None:
    """A hand-started recorder and a lockstep graph without the gate (record_gate 0): the
    first samples could go out before the recorder's reader had matched the writer on its side,
    and be lost with no sequence gap to count them by (CI: 7 of 10001 joint_states neither
    written nor counted lost)."""
    g = RecorderGate(max_lag, 0.001, 2.0)
    assert g.may_start(False, 0.0)  # no recorder in the graph: start at once
    assert not g.may_start(True, 0.0) and not g.may_start(True, 1.9)
    g.progress(0, 1.95)  # ready
    assert g.may_start(True, 1.95) and not g.start_gave_up


def test_sample_0_waits_for_a_silent_recorder_only_until_the_timeout() -> None:
    g = RecorderGate(0, 0.001, 2.0)
    assert not g.may_start(True, 10.0) and not g.may_start(True, 12.0)
    assert g.may_start(True, 12.1) and g.start_gave_up
    assert g.may_start(True, 12.2) and all(g.may_publish(k * MS, 12.2) for k in range(100))


def test_bad_gate_settings_are_refused() -> None:
    with pytest.raises(ValueError):
        RecorderGate(-1, 0.001, 1.0)
    with pytest.raises(ValueError):
        RecorderGate(10, 0.001, 0.0)
