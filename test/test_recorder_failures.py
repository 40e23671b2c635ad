"""Loud, safe recorder failures (issue 13): a write error (disk full, read-only, I/O) closes the
bag valid up to its last flushed chunk with one ERROR line, the graph reacts as configured
(``on_record_failure``), a bag that cannot start is refused in one line before anything moves,
and a bag fed by two publishers of a per-sample topic (two graphs in one namespace) says so."""

from __future__ import annotations

import contextlib
import errno
import json
import os
import signal
import subprocess
import time
from types import SimpleNamespace

import pytest
import yaml
from graph_helpers import Graph, new_domain, release_domain
from graph_helpers import ros_context as ros

from pendulum_ros import topics
from pendulum_ros.analysis.bag import (
    RESERVE_FILE,
    WRITE_ERRORS,
    BagWriteError,
    RecordingBag,
    _Serializer,
    read_bag,
    start_problem,
)
from pendulum_ros.analysis.recording import RecorderAlerts, RecordLedger, close_recording, recorder_status

JS, CMD = topics.JOINT_STATES, topics.COMMAND


def _custom(bag_dir) -> dict:
    return yaml.safe_load((bag_dir / "metadata.yaml").read_text())["rosbag2_bagfile_information"]["custom_data"]


@contextlib.contextmanager
def small_disk(path, size: str = "2m", read_only: bool = False):
    """A tmpfs of ``size`` at ``path`` (root only: skipped with the reason where mount is refused)."""
    path.mkdir()
    opts = f"size={size}" + (",ro" if read_only else "")
    try:
        r = subprocess.run(["mount", "-t", "tmpfs", "-o", opts, "tmpfs", str(path)], capture_output=True, text=True)
    except FileNotFoundError:
        pytest.skip("no mount command: cannot make a small or read-only file system here")
    if r.returncode != 0:
        pytest.skip(f"mount -t tmpfs not permitted here ({r.stderr.strip() or r.returncode})")
    try:
        yield path
    finally:
        subprocess.run(["umount", "-l", str(path)], capture_output=True, timeout=30)


def _record_until_failure(path, n_max: int = 100_000, storage_bio=None):
    """Samples (joint_states + command at 1 ms, a flush every 100 ms of steady time as the
    recorder does) into a RecordingBag through the ledger until a write fails; (ledger, bag,
    error, samples taken, last flushed sample)."""
    bag = RecordingBag(path)
    ser = _Serializer()
    ts = ser.ts
    for topic in (JS, CMD):
        bag.add_topic(topic, f"/{topic}", topics.TYPES[topic], typestore=ts)
    if storage_bio is not None:
        bag.writer.storage.bio = storage_bio(bag.writer.storage.bio)
    led = RecordLedger([JS, CMD], bag.write, "rig", 0.1, 0.0)
    flushed = -1
    for k in range(n_max):
        t = k * 1_000_000
        try:
            raw = bytes(ser.joint_state(t, ["cart", "pendulum"], (0.0, 0.1 * k)))
            due = led.take(JS, raw, t, k + 1, b"D", k * 1e-3)
            due |= led.take(CMD, bytes(ser.float64(0.5)), t + 1, k + 1, b"S", k * 1e-3)
            if due:
                bag.flush()
                flushed = k
        except WRITE_ERRORS as exc:
            return led, bag, exc, k + 1, flushed
    raise AssertionError(f"no write error in {n_max} samples")


def _check_closed_at_last_flush(path, led, bag, exc, taken, flushed) -> tuple[str, dict]:
    failure, line = close_recording(led, bag, path, exc)
    assert failure == line and line.startswith(f"recording {path} failed: ")
    data = read_bag(path)  # valid: metadata.yaml and the MCAP index written
    js = data[f"/{JS}"]
    # everything up to the last flushed chunk is in the bag, nothing after it
    assert len(js) == flushed + 1 and js.t[-1] == pytest.approx(flushed * 1e-3)
    custom = _custom(path)
    per_topic = json.loads(custom["pendulum_ros.per_topic"])
    assert per_topic == {t.lstrip("/"): len(v) for t, v in data.items()}
    unwritten = json.loads(custom["pendulum_ros.unwritten_per_topic"])
    assert unwritten[JS] == taken - len(js) and custom["pendulum_ros.write_error"] in line
    assert f"{taken * 2 - sum(per_topic.values())} messages taken were not written" in line
    assert not (path / RESERVE_FILE).exists()
    return line, per_topic


def test_a_full_disk_closes_the_bag_valid_up_to_its_last_flushed_chunk(tmp_path, figure) -> None:
    with small_disk(tmp_path / "disk", "2m") as disk:
        path = disk / "bag"
        led, bag, exc, taken, flushed = _record_until_failure(path)
        assert isinstance(exc, OSError) and exc.errno == errno.ENOSPC
        line, per_topic = _check_closed_at_last_flush(path, led, bag, exc, taken, flushed)
        assert "No space left on device (ENOSPC)" in line
        from pendulum_ros.cli import plot

        assert plot.main([str(path), "--out", str(tmp_path / "plots")]) == 0
        assert list((tmp_path / "plots").glob("*.png"))
        size = sum(f.stat().st_size for f in path.iterdir())
    figure(
        f"2 MB tmpfs: the write failed at sample {taken} (t = {(taken - 1) * 1e-3:.3f} s); the bag "
        f"({size / 1e6:.2f} MB) holds {per_topic[JS]} samples up to its last flush at t = {flushed * 1e-3:.3f} s; "
        f"ERROR line: {line}"
    )


class _FailingFile:
    """The bag's file, failing with EIO after ``budget`` bytes (part of the failing write lands)."""

    def __init__(self, f, budget: int) -> None:
        self.f, self.budget = f, budget

    def write(self, data) -> int:
        if len(data) > self.budget:
            self.f.write(bytes(data[: self.budget]))
            self.budget = 0
            raise OSError(errno.EIO, os.strerror(errno.EIO))
        self.budget -= len(data)
        return self.f.write(data)

    def __getattr__(self, name):
        return getattr(self.f, name)


def test_an_io_error_in_the_middle_of_a_chunk_closes_the_bag_valid(tmp_path, figure) -> None:
    path = tmp_path / "bag"
    led, bag, exc, taken, flushed = _record_until_failure(path, storage_bio=lambda f: _FailingFile(f, 700_000))
    assert exc.errno == errno.EIO
    line, per_topic = _check_closed_at_last_flush(path, led, bag, exc, taken, flushed)
    assert "Input/output error (EIO)" in line
    figure(f"EIO after 700 kB: {per_topic[JS]} of {taken} samples in the valid bag; {line}")


def test_a_bag_that_cannot_start_is_refused_in_one_line(tmp_path) -> None:
    (tmp_path / "there").mkdir()
    assert "exists already; refusing to overwrite" in start_problem(tmp_path / "there", 0.0)
    assert start_problem(tmp_path / "new" / "bag", 0.0) == ""
    with small_disk(tmp_path / "ro", "1m", read_only=True) as ro:
        assert start_problem(ro / "bag", 0.0).endswith(f"{ro} is on a read-only file system")
        with pytest.raises(BagWriteError, match="read-only file system"):
            RecordingBag(ro / "bag")
    with small_disk(tmp_path / "small", "2m") as small:
        reason = start_problem(small / "bag", 64.0)
        assert "MB free on its file system, below the 64 MB a recording needs to start (min_free_mb)" in reason
        with pytest.raises(BagWriteError, match="min_free_mb"):
            RecordingBag(small / "bag", min_free_mb=64.0)
        assert not (small / "bag").exists()  # nothing was created


def _in_process(main, argv, capfd) -> tuple[int, str]:
    """``main(argv)`` in this process (its signal handlers restored afterwards): (status, stderr)."""
    handlers = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    domain = new_domain()
    old = os.environ.get("ROS_DOMAIN_ID")
    os.environ["ROS_DOMAIN_ID"] = str(domain)
    try:
        rc = main(argv)
    finally:
        for s, h in handlers.items():
            signal.signal(s, h)
        if old is None:
            os.environ.pop("ROS_DOMAIN_ID", None)
        else:
            os.environ["ROS_DOMAIN_ID"] = old
        release_domain(domain)
    return rc, capfd.readouterr().err


def test_the_recorder_and_the_graph_refuse_a_bag_they_cannot_start_before_anything_moves(tmp_path, capfd) -> None:
    from pendulum_ros.nodes import recorder
    from pendulum_ros.nodes.graph import run_graph

    with small_disk(tmp_path / "ro", "1m", read_only=True) as ro, small_disk(tmp_path / "small", "2m") as small:
        cases = [
            (recorder.main, ["--ros-args", "-p", f"record:={ro / 'bag'}"], "read-only file system"),
            (recorder.main, ["--ros-args", "-p", f"record:={small / 'bag'}"], "below the 64 MB"),
            (run_graph, ["--ros-args", "-p", "system:=rotary", "-p", f"record:={ro / 'bag'}"], "read-only"),
            # the free-space minimum is the recorder's own: its process refuses, before the driver exists
            (run_graph, ["--ros-args", "-p", "system:=rotary", "-p", f"record:={small / 'bag'}"], "min_free_mb"),
        ]
        for main, argv, reason in cases:
            rc, err = _in_process(main, argv, capfd)
            lines = [ln for ln in err.splitlines() if ln.strip() and "[INFO]" not in ln]
            assert rc == 2 and len(lines) == 1 and reason in lines[0] and lines[0].startswith("error: "), (argv, err)
            assert "Traceback" not in err and "samples" not in err  # no run, no driver report
        assert not (small / "bag").exists()


def test_the_graph_stops_or_goes_on_when_its_recording_fails_as_configured(capfd) -> None:
    from pendulum_ros.nodes.graph import Composition, Graph

    for reaction, finished in (("stop", True), ("continue", False)):
        graph = Graph()
        graph.composition = Composition(record="bag", record_in_process=True, on_record_failure=reaction)
        graph.nodes = {"recorder": SimpleNamespace(failure="recording bag failed: No space left on device")}
        assert graph.finished() is finished and graph.finished() is finished
        err = capfd.readouterr().err.strip().splitlines()
        assert len(err) == 1 and graph.record_failure, err  # said once
        if reaction == "stop":
            assert err[0].startswith("error: the recorder failed during the run") and "u = 0" in err[0]
            assert graph.failure
        else:
            assert err[0].startswith("warning: ") and "goes on unrecorded" in err[0] and not graph.failure
    with ros("-p", "on_record_failure:=later") as ctx, pytest.raises(ValueError, match="on_record_failure"):
        from pendulum_ros.nodes.graph import read_composition

        read_composition(ctx)


def test_two_publishers_of_a_per_sample_topic_are_counted_and_named() -> None:
    """The ledger: a second publisher while the first still sends is mixed (warned once, then again
    for a third); one that replaces a silent one (a restart) is not."""
    led = RecordLedger([JS, topics.MODE], lambda *a: None, "wall")
    led.name([(b"A", "/driver"), (b"B", "/driver")])
    alerts = RecorderAlerts()
    for k in range(10):  # A alone, then A and B interleaved
        led.take(JS, b"x", k, k + 1, b"A", now=k * 0.001)
    assert led.mixed() == {} and alerts.due(led, "bag", 0.01) == []
    for k in range(10, 20):
        led.take(JS, b"x", k, k + 1, b"A", now=k * 0.001)
        led.take(JS, b"y", k, k - 9, b"B", now=k * 0.001)
    assert led.mixed() == {JS: 2} and led.lost == 0
    lines = alerts.due(led, "bag", 1.5)
    assert lines == [
        "recording bag: joint_states from 2 publishers (/driver 20, /driver 10): two graphs in one namespace? "
        "the bag mixes their messages"
    ]
    assert alerts.due(led, "bag", 3.0) == []  # said once
    led.take(JS, b"z", 30, 1, b"C", now=0.03)
    assert led.mixed() == {JS: 3} and "joint_states from 3 publishers" in alerts.due(led, "bag", 4.0)[0]
    custom = led.custom_data()
    assert json.loads(custom["pendulum_ros.publishers_per_topic"]) == {JS: 3}
    assert json.loads(custom["pendulum_ros.publishers"])[JS] == [["/driver", 20], ["/driver", 10], ["gid 43", 1]]
    assert recorder_status(led, "")[0] == 1 and "MIXED: joint_states from 3" in led.closing_message("bag")
    # a restarted driver: the new publisher appears after the old one went silent
    restart = RecordLedger([JS], lambda *a: None, "wall")
    restart.take(JS, b"x", 1, 1, b"A", now=0.0)
    restart.take(JS, b"x", 2, 1, b"B", now=5.0)
    assert restart.mixed() == {} and json.loads(restart.custom_data()["pendulum_ros.publishers_per_topic"]) == {JS: 2}
    # the depth-1 state topics and diagnostics have publishers of their own: never "mixed"
    state = RecordLedger([topics.MODE], lambda *a: None, "wall")
    state.take(topics.MODE, b"m", 1, 1, b"A", now=0.0)
    state.take(topics.MODE, b"m", 2, 1, b"B", now=0.0)
    assert state.mixed() == {}


def _publish_joint_states(ctx, nodes, recorder, samples: int, frame_id: str = "") -> None:
    """``samples`` joint_states from each of ``nodes`` (interleaved), spun with ``recorder``."""
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import JointState

    from pendulum_ros.nodes.common import SAMPLE_QOS

    executor = SingleThreadedExecutor(context=ctx)
    for n in (recorder, *nodes):
        executor.add_node(n)
    pubs = [n.create_publisher(JointState, JS, SAMPLE_QOS) for n in nodes]
    end = time.monotonic() + 30
    while recorder.subscriptions_by_topic[JS].get_publisher_count() < len(pubs) and time.monotonic() < end:
        executor.spin_once(timeout_sec=0.02)
    msg = JointState(name=["cart", "pendulum"], position=[0.0, 0.0])
    msg.header.frame_id = frame_id
    for k in range(samples):
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(k * 1_000_000, 1_000_000_000)
        for p in pubs:
            p.publish(msg)
        executor.spin_once(timeout_sec=0.0)
    end = time.monotonic() + 30
    while recorder.ledger.taken[JS] < samples * len(pubs) and not recorder.failure and time.monotonic() < end:
        executor.spin_once(timeout_sec=0.02)
    recorder.after_batch(time.monotonic() + 2.0)  # the next warning round
    executor.shutdown()


def test_a_recorder_fed_by_two_graphs_warns_and_its_bag_shows_it(tmp_path, capfd) -> None:
    from rclpy.node import Node
    from rclpy.parameter import Parameter

    from pendulum_ros.nodes.recorder import RecorderNode

    bag_dir = tmp_path / "bag"
    with ros() as ctx:
        rec = RecorderNode(
            context=ctx,
            parameter_overrides=[Parameter("record", value=str(bag_dir)), Parameter("topics", value=[JS])],
        )
        drivers = [Node("driver", context=ctx, namespace="/") for _ in range(2)]
        try:
            _publish_joint_states(ctx, drivers, rec, 300)
            assert recorder_status(rec.ledger, rec.failure)[0] == 1
        finally:
            rec.destroy_node()
            for d in drivers:
                d.destroy_node()
    err = capfd.readouterr().err
    warnings = [ln for ln in err.splitlines() if "two graphs in one namespace?" in ln]
    assert len(warnings) == 1 and "joint_states from 2 publishers (/driver " in warnings[0], err
    assert "MIXED: joint_states from 2 publishers (/driver 300, /driver 300)" in err
    custom = _custom(bag_dir)
    assert json.loads(custom["pendulum_ros.publishers_per_topic"]) == {JS: 2}
    assert [name for name, _n in json.loads(custom["pendulum_ros.publishers"])[JS]] == ["/driver", "/driver"]
    assert len(read_bag(bag_dir)[f"/{JS}"]) == 600 and custom["pendulum_ros.lost"] == "0"


def test_an_in_process_recorder_that_fills_its_disk_fails_once_and_loudly(tmp_path, capfd, figure) -> None:
    """The composed process's recorder (record_in_process): its callback must not die with the
    write error (the finding: an uncaught OSError killed its thread)."""
    from rclpy.node import Node
    from rclpy.parameter import Parameter

    from pendulum_ros.nodes.recorder import RecorderNode

    with small_disk(tmp_path / "disk", "2m") as disk, ros() as ctx:
        bag_dir = disk / "bag"
        rec = RecorderNode(
            context=ctx,
            parameter_overrides=[
                Parameter("record", value=str(bag_dir)),
                Parameter("min_free_mb", value=0.0),
                Parameter("flush_period", value=0.05),
            ],
        )
        driver = Node("driver", context=ctx)
        try:
            _publish_joint_states(ctx, [driver], rec, 3000, frame_id="f" * 1000)  # 1 kB messages
            failure = rec.failure
            level = recorder_status(rec.ledger, rec.failure)
        finally:
            rec.destroy_node()
            driver.destroy_node()
        samples = len(read_bag(bag_dir)[f"/{JS}"])
        assert json.loads(_custom(bag_dir)["pendulum_ros.per_topic"])[JS] == samples
    err = capfd.readouterr().err
    errors = [ln for ln in err.splitlines() if "[ERROR]" in ln]
    assert failure and level == (2, failure) and len(errors) == 1 and failure in errors[0], err
    assert "No space left on device (ENOSPC); the bag is closed valid" in failure and "Traceback" not in err
    figure(f"in-process recorder, 2 MB tmpfs: {samples} of 3000 samples (1 kB each) in the valid bag; {errors[0]}")


def test_a_graph_whose_recorder_fills_its_disk_stops_the_run(tmp_path, figure) -> None:
    """The composed lockstep graph with its recorder process on a 3 MB disk: the recorder closes
    the bag valid and exits 1 with one ERROR line, the graph stops the run (u = 0) and exits 1."""
    with small_disk(tmp_path / "disk", "3m") as disk:
        bag_dir = disk / "bag"
        with Graph(tmp_path) as g:
            p = g.start(
                "graph",
                "supervisor",
                "--ros-args",
                *("-p", "system:=linear", "-p", "lockstep:=true", "-p", "duration:=20.0"),
                *("-p", f"record:={bag_dir}", "-p", "min_free_mb:=0.0", "-p", "flush_period:=0.2"),
            )
            rc = p.wait(timeout=300)
            out = p.output()
        data = read_bag(bag_dir)
        custom = _custom(bag_dir)
    errors = [ln for ln in out.splitlines() if "[ERROR]" in ln]
    assert rc == 1 and len(errors) == 1 and "No space left on device (ENOSPC)" in errors[0], out
    assert "Traceback" not in out
    assert "error: the recorder exited with status 1 during the run: the run stops, u = 0" in out
    assert out.count("exited with status") == 1  # said once
    driver = next(ln for ln in out.splitlines() if ln.startswith("driver: "))
    ran = int(driver.split()[1])
    assert ran < 20001  # stopped before the end of its 20 s
    js = data[f"/{JS}"]
    assert (
        json.loads(custom["pendulum_ros.per_topic"])[JS] == len(js) and "ENOSPC" in custom["pendulum_ros.write_error"]
    )
    figure(
        f"3 MB tmpfs, composed lockstep linear graph (20 s asked): recorder exit 1, graph exit {rc}, "
        f"run stopped after {ran} samples; the bag holds {len(js)} samples up to t = {js.t[-1]:.3f} s; {errors[0]}"
    )
