"""Real-time stamps carry the ROS clock (epoch + (k - lag) dt); lockstep keeps simulation time
from 0 (issue 15). The core's epoch arithmetic, without ROS: the driver's ledger, the sample-stamp
rule of an exclusive input, the recorder's clock rule, the supervisor's run time."""

from __future__ import annotations

import pytest
from test_recording import Bag, js  # the fake bag and JointState of the ledger's own tests

from pendulum_ros import topics
from pendulum_ros.analysis.recording import RECORDED, RecordLedger
from pendulum_ros.loop.driver import CommandLedger
from pendulum_ros.loop.inputs import SampleStamps
from pendulum_ros.loop.supervision import SupervisorConfig, SupervisorLoop

S = 1_000_000_000
DT, DT_NS = 0.005, 5_000_000
#: a ROS clock reading of an afternoon in 2025, off the 5 ms grid by 1.7 ms
ROS_NOW = 1_750_000_000 * S + 123_456_789 + 1_700_000


# ------------------------------------------------------------------ the driver's ledger
@pytest.mark.parametrize("lag", [0, 1])
def test_a_real_time_ledger_stamps_with_the_ros_clock_on_the_sample_grid(lag: int) -> None:
    led = CommandLedger(DT, lag, 0.03, lockstep=False)
    assert not led.started
    epoch = led.start(ROS_NOW, 1)  # the first tick publishes sample 1
    assert led.started and epoch % DT_NS == 0 and led.epoch_ns == epoch
    first = led.stamp_ns(1)
    assert abs(first - ROS_NOW) <= DT_NS // 2  # sample 1 within half a period of the ROS clock
    assert [led.stamp_ns(k) - epoch for k in range(4)] == [max(0, k - lag) * DT_NS for k in range(4)]
    assert led.stamp(3) == pytest.approx(led.stamp_ns(3) / 1e9)
    for k in range(10):
        led.published(k, k * DT)
    for k in range(lag + 1, 10):
        assert led.answered_sample(led.stamp_ns(k)) == k  # a command names its sample back
    assert led.answered_sample(led.stamp_ns(4) + DT_NS // 5) == 4  # off the grid by < dt/4
    assert led.answered_sample(led.stamp_ns(4) + DT_NS // 3) is None
    # stamps from 0 (a stale lockstep habit, a made-up stamp) name nothing in a real-time run
    assert [led.answered_sample(k * DT_NS) for k in range(10)] == [None] * 10
    assert led.answered_sample(epoch) == (lag if lag else 0)  # the epoch names the newest stamped so
    assert led.answered_sample(led.stamp_ns(20)) is None  # not published yet


def test_a_lockstep_ledger_keeps_simulation_time_from_0() -> None:
    led = CommandLedger(0.001, 0, 10.0, lockstep=True)
    assert led.started and led.epoch_ns == 0
    assert [led.stamp_ns(k) for k in (0, 1, 999, 123_456)] == [0, 1_000_000, 999_000_000, 123_456_000_000]
    # exactly the stamps of rig time k dt rounded to ns, as before the epoch (the bit-for-bit graph)
    assert all(led.stamp_ns(k) == round(k * 0.001 * 1e9) for k in range(0, 2_000_000, 997))


# ------------------------------------------------------------------ an exclusive input's stamps
def test_the_first_stamp_of_a_verified_publisher_is_taken_wherever_it_is() -> None:
    epoch = ROS_NOW // DT_NS * DT_NS
    st = SampleStamps(DT_NS)
    st.restart()  # the driver verified: its clock starts the reference
    assert st.take(epoch + DT_NS) and st.take(epoch + 2 * DT_NS) and st.last == epoch // DT_NS + 2
    # spoofs afterwards (1e6 s, 5 s, -100 s, 2**31 - 1 s, a stamp from 0): refused, reference kept
    spoofs = [10**6 * S, 5 * S, -100 * S, (2**31 - 1) * S, DT_NS]
    assert not any(st.take(s) for s in spoofs) and st.refused == len(spoofs)
    assert st.take(epoch + 3 * DT_NS)
    # off the grid is refused even as a first stamp; a negative one too
    for bad in (epoch + DT_NS // 2, -DT_NS):
        st.restart()
        assert not st.take(bad)


def test_without_a_verified_publisher_a_far_first_stamp_waits_for_its_continuation() -> None:
    # a crowded input (the spoofer beside the driver): no restart, so no stamp sets the reference
    epoch = ROS_NOW // DT_NS * DT_NS
    st = SampleStamps(DT_NS)
    assert not st.take((2**31 - 1) * S) and not st.take(10**6 * S)  # lone spoofs
    assert not st.take(epoch + DT_NS) and st.take(epoch + 2 * DT_NS)  # the driver, from its second sample
    st2 = SampleStamps(DT_NS)  # lockstep from 0 as before
    assert st2.take(0) and st2.take(DT_NS)


# ------------------------------------------------------------------ the recorder's clock rule
class Clock:
    """The recorder's ROS clock, counting how often the ledger asks it."""

    def __init__(self, now_ns: int) -> None:
        self.now_ns, self.asked = now_ns, 0

    def __call__(self) -> int:
        self.asked += 1
        return self.now_ns


def test_a_real_time_first_stamp_near_the_recorders_ros_clock_is_the_bags_clock() -> None:
    bag, clock = Bag(), Clock(ROS_NOW + 3_000_000)  # the recorder reads its clock 3 ms later
    led = RecordLedger(RECORDED, bag, ros_clock=clock)
    drv = b"d" * 16
    epoch = ROS_NOW // DT_NS * DT_NS
    for k in range(1, 200):
        led.take(topics.JOINT_STATES, js(epoch + k * DT_NS), source_ns=epoch + k * DT_NS + 1, gid=drv, now=k * DT)
    assert bag.times(topics.JOINT_STATES) == [epoch + k * DT_NS for k in range(1, 200)]
    assert clock.asked == 1  # once, for the first stamp: never per message
    # /rosout and /diagnostics published between samples 10 and 11 are written at sample 10
    mid = epoch + 10 * DT_NS + DT_NS // 2
    led.take(topics.ROSOUT, b"log", source_ns=mid, seq=1, gid=b"s" * 16, now=1.0)
    led.take(topics.DIAGNOSTICS, b"diag", source_ns=mid, seq=1, gid=b"s" * 16, now=1.0)
    assert bag.times(topics.ROSOUT) == bag.times(topics.DIAGNOSTICS) == [epoch + 10 * DT_NS]
    assert led.mixed() == {}  # rosout is every node's: not a per-sample topic


def test_a_namespaced_recorder_takes_only_its_namespaces_rosout_lines() -> None:
    from rcl_interfaces.msg import Log
    from rclpy.serialization import deserialize_message, serialize_message

    def line(name: str) -> bytes:
        return serialize_message(Log(level=20, name=name, msg="x" * 7, file="f", function="g", line=1))

    names = ["rig_a.driver", "rig_b.driver", "rig_a.sub.supervisor", "rig_ab.driver", "driver"]
    for ns, want in (("/rig_a", names[0:3:2]), ("/", names), ("", names)):
        bag = Bag()
        led = RecordLedger(RECORDED, bag, namespace=ns)
        led.take(topics.JOINT_STATES, js(0), source_ns=1, gid=b"d" * 16)
        for i, name in enumerate(names):
            led.take(topics.ROSOUT, line(name), source_ns=2 + i, seq=1, gid=name.encode().ljust(16, b"_"))
        led.take(topics.ROSOUT, b"\x00\x01\x00\x00\x01", source_ns=9, seq=1, gid=b"m" * 16)  # truncated
        led.take(topics.JOINT_STATES, js(DT_NS), source_ns=10, gid=b"d" * 16)
        taken = [raw for tp, _, raw in bag.rows if tp == topics.ROSOUT]
        assert [deserialize_message(raw, Log).name for raw in taken[: len(want)]] == want, ns
        assert len(taken) == len(want) + (ns in ("/", ""))  # unfiltered, the malformed line is kept as it is
        assert led.taken[topics.ROSOUT] == len(taken)  # another rig's lines are not even counted


def test_a_first_stamp_far_from_both_0_and_the_ros_clock_is_not_the_bags_clock() -> None:
    bag = Bag()
    led = RecordLedger(RECORDED, bag, ros_clock=Clock(ROS_NOW))
    drv = b"d" * 16
    led.take(topics.JOINT_STATES, js((2**31 - 1) * S), source_ns=1, gid=drv, now=0.0)  # a spoofed first
    led.take(topics.JOINT_STATES, js(ROS_NOW - 2 * S), source_ns=2, gid=drv, now=0.0)  # 2 s off the clock
    assert bag.times(topics.JOINT_STATES) == [0, 0] and led.t_ns == 0  # written at the current sample
    led.take(topics.JOINT_STATES, js(ROS_NOW - 2 * S + DT_NS), source_ns=3, gid=drv, now=0.0)
    assert led.t_ns == ROS_NOW - 2 * S + DT_NS  # a publisher that goes on from it is followed
    lockstep = RecordLedger(RECORDED, Bag(), ros_clock=Clock(ROS_NOW))
    lockstep.take(topics.JOINT_STATES, js(0), source_ns=1, gid=drv, now=0.0)
    assert lockstep.t_ns == 0 and lockstep.samples == 1  # simulation time from 0 is a clock too


# ------------------------------------------------------------------ the supervisor's run time
def test_the_supervisors_run_time_counts_from_the_drivers_epoch(rotary_rig) -> None:
    dt = rotary_rig.sample_period
    loop = SupervisorLoop(rotary_rig, SupervisorConfig(reference_steps=((0.2, 0.3),), driver_timeout=0.1))
    epoch = ROS_NOW // DT_NS * DT_NS
    loop.set_epoch(epoch)
    # this supervisor's first estimate is sample 30 (it joined late): run time is still 0.15 s
    for k in (30, 40):
        stamp = epoch + k * DT_NS
        loop.estimate((stamp - loop.epoch_ns) / 1e9, stamp, (0.0, 0.0, 0.0, 0.0), 1.0)
    assert loop.t_rel == pytest.approx(40 * dt) and loop.sample[3] == 0.3  # the step at 0.2 s run time
    loop.liveness.joint_states(epoch + 40 * DT_NS, 1.0)
    loop.liveness.tick(1.0)
    reason = ""
    for i in range(1, 40):
        reason = loop.liveness.tick(1.0 + i * 0.005) or reason
    assert reason.endswith("after the one at t=0.2000 s"), reason  # run time, not 1.75e9 s
    # before the epoch is heard, run time counts from the first sample seen
    early = SupervisorLoop(rotary_rig, SupervisorConfig())
    early.estimate(ROS_NOW / 1e9, ROS_NOW, (0.0, 0.0, 0.0, 0.0), 1.0)
    assert early.t_rel == 0.0
    early.set_epoch(epoch)
    early.estimate(5 * dt, epoch + 5 * DT_NS, (0.0, 0.0, 0.0, 0.0), 1.1)
    assert early.t_rel == pytest.approx(5 * dt)


def test_before_the_epoch_is_heard_texts_give_run_time_from_the_first_sample(rotary_rig) -> None:
    # a loaded machine matched driver/epoch late: a fault before it said t=1797354627.0800 s
    loop = SupervisorLoop(rotary_rig, SupervisorConfig(driver_timeout=0.1))
    first = ROS_NOW // DT_NS * DT_NS
    for k in (0, 10):
        stamp = first + k * DT_NS
        loop.estimate(stamp / 1e9, stamp, (0.0, 0.0, 0.0, 0.0), 1.0)
    loop.liveness.joint_states(first + 10 * DT_NS, 1.0)
    reason = ""
    for i in range(40):
        reason = loop.liveness.tick(1.0 + i * 0.005) or reason
    assert reason.endswith("after the one at t=0.0500 s"), reason


# ------------------------------------------------------------------ one recorded real-time run
@pytest.mark.timeout(180)
def test_a_recorded_real_time_run_lines_up_with_rosout_and_diagnostics(tmp_path, figure) -> None:
    import time

    import numpy as np
    from graph_helpers import Graph

    from pendulum_ros.analysis.bag import read_bag

    bag_dir, dt = tmp_path / "bag", 0.005
    args = ("supervisor", "--ros-args", "-p", "system:=rotary", "-p", "duration:=3.0", "-p", f"record:={bag_dir}")
    wall_before = time.time()
    with Graph(tmp_path) as g:
        graph = g.start("graph", *args)
        assert graph.wait(timeout=150) == 0, graph.output()[-3000:]
    wall_after = time.time()
    # the end waits for the recorder's last sample, compared in integer ns: a ROS-clock stamp
    # through float seconds came back up to 128 ns off (above it for 3 in 8 stamps), never "written"
    assert "had not written the last sample" not in graph.output(), graph.output()[-3000:]
    bag = read_bag(bag_dir)
    js = bag["/joint_states"]
    stamps = js.fields["stamp"]
    # the samples carry the ROS clock of the run (system time), their bag time is their stamp
    assert wall_before < stamps[0] and stamps[-1] < wall_after, (wall_before, stamps[[0, -1]], wall_after)
    assert np.allclose(js.t, stamps, rtol=0, atol=1e-6)
    assert 2.9 <= stamps[-1] - stamps[0] <= 3.0 + 1e-6  # 3 s of run: the duration in stamps
    epoch = bag["/driver/epoch"].fields["data"][-1] * 1e-9
    k = (stamps - epoch) / dt
    assert np.all(np.abs(k - np.round(k)) < 1e-3) and np.round(k).min() >= 1  # epoch + k dt: on the grid
    log = bag["/rosout"]
    lines = list(zip(log.t, log.fields["stamp"], log.fields["name"], log.fields["msg"]))
    start_line = next(ln for ln in lines if ln[2] == "driver" and "real time" in ln[3])
    assert abs(start_line[1] - stamps[0]) < 1.0, start_line  # logged within a second of its first sample
    modes = bag["/supervisor/mode"]
    offsets = {}
    for new in ("swingup", "catch"):
        said = next(ln for ln in lines if ln[2] == "supervisor" and f"-> {new}" in ln[3])
        mode_t = next(t for t, m in zip(modes.t, modes.fields["data"]) if m.startswith(new))
        offsets[new] = said[0] - mode_t
        assert abs(offsets[new]) <= 2 * dt + 1e-6, (new, said, mode_t)  # the same sample, give or take one
        # the supervisor's run time from the epoch: the sample it was handling, at most a few samples
        # before the newest one the driver had published when the line went out (its bag time)
        run_t = float(said[3].split("t=")[1].split(":")[0])
        assert -1e-3 <= (said[0] - epoch) - run_t <= 0.1, (said, epoch)
        assert abs(said[1] - said[0]) < 0.5  # the line's own (wall) stamp beside its sample's
    diag = bag["/diagnostics"]
    d_stamp = diag.fields["stamp"]
    assert len(diag) >= 3 and np.all(diag.t >= js.t[0]) and np.all(diag.t <= js.t[-1])  # in the bag's range
    # published during the run: within half a second of their bag time (their sample); the ones
    # published before the first sample went out or after the last are written at that sample
    # (recorder.md). Which those are is not told by the stamps: a sample's stamp is its place on
    # the sample grid, which falls behind the wall clock by the ticks the driver lost
    # (msg_docs/driver.md), so a line stamped after the last sample's stamp may still be published
    # before that sample, and is written at an earlier one.
    near = np.abs(d_stamp - diag.t) < 0.5
    at_an_end = (diag.t == js.t[0]) | (diag.t == js.t[-1])
    assert near.sum() >= 3 and np.all(near | at_an_end), d_stamp - diag.t
    assert np.all(d_stamp >= wall_before) and np.all(d_stamp <= wall_after)
    figure(
        f"real-time rotary run, 3 s recorded: joint_states stamps {stamps[0]:.3f} .. {stamps[-1]:.3f} s (ROS "
        f"clock; wall clock {wall_before:.3f} before the start, {wall_after:.3f} after the end); /rosout "
        f"'-> swingup' and '-> catch' at {offsets['swingup'] * 1e3:+.1f} ms and {offsets['catch'] * 1e3:+.1f} ms "
        f"bag time from their supervisor/mode messages; /diagnostics header stamps minus bag time: "
        f"{np.abs(d_stamp[near] - diag.t[near]).max() * 1e3:.1f} ms at most over {near.sum()} messages"
    )
