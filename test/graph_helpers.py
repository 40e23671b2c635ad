"""Starting graph processes in tests: isolated ROS domain, loopback only, hard kill deadlines."""

from __future__ import annotations

import contextlib
import copy
import fcntl
import math
import os
import random
import tempfile
import time
from pathlib import Path

from pendulum_ros.nodes.record_loop import HARD_DEADLINE
from pendulum_ros.perf.processes import ChildProcess, pendulum_ros_command

REPO = Path(__file__).resolve().parent.parent
_LOCKS = Path(tempfile.gettempdir()) / "pendulum_ros_test_domains"
_held: dict[int, int] = {}  # domain -> fd of its lock file
_released: dict[int, float] = {}  # domain -> when this session last released it (time.monotonic)
_rng = random.Random()


def ros_env(domain: int) -> dict[str, str]:
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["PYTHONUNBUFFERED"] = "1"
    env.pop("ROS_LOCALHOST_ONLY", None)
    return env


def _mapped_shm() -> set[str]:
    """Files in /dev/shm that some process maps or holds open now."""
    used: set[str] = set()
    for pid in os.listdir("/proc"):
        if not pid.isdigit():
            continue
        try:
            with open(f"/proc/{pid}/maps") as maps:
                used.update(line.split(None, 5)[-1].strip() for line in maps if "/dev/shm/" in line)
            for fd in os.listdir(f"/proc/{pid}/fd"):
                target = os.readlink(f"/proc/{pid}/fd/{fd}")
                if target.startswith("/dev/shm/"):
                    used.add(target)
        except OSError:
            continue
    return used


def remove_stale_fastdds_files(shm: Path = Path("/dev/shm")) -> int:
    """Fast DDS's shared-memory segments and ports left by processes that were SIGKILLed (the
    suite kills hundreds): files no process maps or holds open. A stale port that a new
    participant of the same domain reuses is a suspect in runs where readers got nothing
    (msg_docs/recorder.md; Fast-DDS issues #5053, #5469); Fast DDS's own `fastdds shm clean` does
    the same. The suite removes them at its start and after each Graph's processes have ended.
    Returns how many."""
    if not shm.is_dir():
        return 0
    used = _mapped_shm()
    removed = 0
    for path in shm.iterdir():
        name = path.name
        if not (name.startswith("fastdds_") or name.startswith("sem.fastdds_")) or str(path) in used:
            continue
        try:
            path.unlink()
            removed += 1
        except OSError:
            pass
    return removed


#: The highest ROS domain a test takes (new_domain)
MAX_DOMAIN = 101


def new_domain() -> int:
    """A ROS domain no other test session on this machine is using (a lock file per domain),
    so two test runs at once (or a benchmark) never see each other's topics. Only 1..101, as
    ROS 2's "About Domain ID" advises and its domain_coordinator picks: a higher domain's
    discovery and data ports (7400 + 250 * domain + ...) lie in Linux's ephemeral port range
    (32768-60999 here), where any process's outgoing socket may hold one a participant needs."""
    _LOCKS.mkdir(exist_ok=True)
    # the domain this session released longest ago first (never used ones first, at random): a
    # composed graph's recorder process, killed with its graph, drains for up to 15 s after the
    # test released the domain, and must not meet the next test's participants there
    candidates = [d for d in range(1, MAX_DOMAIN + 1) if d not in _held]
    _rng.shuffle(candidates)
    candidates.sort(key=lambda d: _released.get(d, -math.inf))
    for d in candidates:
        fd = os.open(_LOCKS / f"{d}.lock", os.O_CREAT | os.O_RDWR, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            continue
        _held[d] = fd
        return d
    raise RuntimeError("no free ROS domain for a test graph")


def release_domain(domain: int) -> None:
    fd = _held.pop(domain, None)
    if fd is not None:
        os.close(fd)  # closing releases the lock
        _released[domain] = time.monotonic()


#: How long a recorder process may take to end after SIGINT: its drain (at most 3 s) and the close,
#: within the deadline after which it ends itself (SIGALRM, a nonzero exit), plus a margin; on a
#: loaded machine a recorder that had drained for its 3 s was SIGKILLed at the default 5 s grace
RECORDER_GRACE = HARD_DEADLINE + 5.0


class Proc(ChildProcess):
    """A process of the graph (``python -m pendulum_ros ARGS`` from the repository), in its own
    session, its output in ``log``; always killed by ``stop()`` (SIGINT, SIGKILL after a grace)."""

    def __init__(self, args: list[str], env: dict[str, str], log: Path) -> None:
        super().__init__(pendulum_ros_command(args), env, log, cwd=REPO, stacks=True)


#: Lines of each process's log a failed graph test prints
TAIL_LINES = 40


class Graph:
    """Context manager over the processes of one test; kills all of them on exit."""

    def __init__(self, tmp: Path) -> None:
        self.tmp = tmp
        self.domain = new_domain()
        self.env = ros_env(self.domain)
        self.procs: list[Proc] = []

    def start(self, name: str, *args: str) -> Proc:
        proc = Proc(list(args), self.env, self.tmp / f"{name}.log")
        self.procs.append(proc)
        return proc

    def __enter__(self) -> Graph:
        return self

    def __exit__(self, exc_type, *exc) -> None:
        if exc_type is not None:  # a failed test shows what each process said (and where it is)
            self.report(TAIL_LINES)
        for p in self.procs:
            p.stop()
        remove_stale_fastdds_files()  # its killed processes' ports, before another test reuses the domain
        release_domain(self.domain)

    def report(self, lines: int) -> None:
        """Print (pytest shows it under the failure) the last ``lines`` of each process's log,
        with the threads' stacks of those still running."""
        for p in self.procs:
            p.dump_stacks()
            state = "running" if p.running() else f"exit {p.p.returncode}"
            tail = p.output().splitlines()[-lines:]
            print(f"----- {p.name} ({state}), last {len(tail)} lines -----", *tail, sep="\n")


def start_nodes(g: Graph, common: list[str], bag_dir, *sup_params: str) -> dict:
    """The graph as separate processes (driver started later by the caller), with a recorder."""
    procs = {
        "recorder": g.start("recorder", "recorder", "--ros-args", "-p", f"record:={bag_dir}"),
        "estimator": g.start("estimator", "estimator", *common),
        "lqr": g.start("lqr", "lqr_controller", *common),
        "dynamic": g.start("dynamic", "dynamic_controller", *common),
        "supervisor": g.start("supervisor", "supervisor", *common, "-p", "standalone:=true", *sup_params),
    }
    return procs


def wait_graph_connected(obs, ns: str = "", timeout: float = 60) -> None:
    """The separate-process graph is up and matched: the supervisor idles and has a publisher on
    each of its inputs (its diagnostics say so). Before that, a driver started now could run
    samples that a late-matched reader never sees (seen on a loaded machine: a supervisor that had
    no controller answer at the catch)."""
    wait_for(lambda: "idle" in obs.mode, timeout, "supervisor up")
    keys = ("matched_lqr", "matched_dynamic", "matched_state_estimate")
    wait_for(
        lambda: all(int(obs.diag_value(f"{ns}/supervisor", k) or 0) >= 1 for k in keys),
        timeout,
        "the supervisor matched to the estimator and both controllers",
    )
    # and each controller to the estimator (one that has not matched yet never answers, and the
    # supervisor would fall back to the other at the catch)
    wait_for(
        lambda: all(
            int(obs.diag_value(f"{ns}/{c}_controller", "matched_state_estimate") or 0) >= 1 for c in ("lqr", "dynamic")
        ),
        timeout,
        "both controllers matched to the estimator",
    )


def start_driver(g: Graph, common: list[str], *extra: str):
    """The driver of a ``start_nodes`` graph. In lockstep it starts once all 4 readers of
    ``joint_states`` have matched (estimator, supervisor, recorder, the test's observer): a late
    match would miss the first samples, or all of a short lockstep run (``start_readers``)."""
    return g.start("driver", "driver", *common, "-p", "start_readers:=4", *extra)


def balance_then_stop_lqr(g: Graph, obs, procs: dict, common: list[str], sig) -> None:
    """Separate-process graph (``start_nodes``): start the driver once connected, balance on lqr
    for a while, send ``sig`` to the lqr controller, and wait for the fallback to dynamic."""
    wait_graph_connected(obs)
    start_driver(g, common)
    wait_for(lambda: obs.mode.startswith("balance lqr"), 120, "balance with lqr")
    start = len(obs.modes)
    wait_for(lambda: len(obs.modes) >= start + 2, 60, "balancing for a while")
    procs["lqr"].signal(sig)
    wait_for(lambda: obs.mode.startswith("balance dynamic"), 60, "fallback to dynamic")


def wait_for(predicate, timeout: float, what: str, poll: float = 0.05) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return
        time.sleep(poll)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


class Observer:
    """An rclpy node in the test process: watches the mode topic and sets parameters.

    Spins in a background thread; ``close()`` (always called by the context
    manager) stops it without calling shutdown from another thread mid-spin.
    """

    def __init__(self, domain: int, namespace: str = "") -> None:
        import threading

        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from std_msgs.msg import String

        from pendulum_ros.nodes.common import STATE_QOS

        # the latched topics' last value on joining, then every change: two graphs' drivers (or
        # supervisors) that publish within a millisecond must not replace each other in a depth-1 queue
        watch_qos = copy.copy(STATE_QOS)
        watch_qos.depth = 100
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        self.ctx = Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = rclpy.create_node("test_observer", context=self.ctx, namespace=namespace or "/")
        from std_msgs.msg import Float64

        from pendulum_ros.nodes.common import SAMPLE_QOS

        self.modes: list[str] = []
        self.commands: list[float] = []
        self.node.create_subscription(String, "supervisor/mode", lambda m: self.modes.append(m.data), watch_qos)
        self.node.create_subscription(Float64, "command", lambda m: self.commands.append(m.data), SAMPLE_QOS)
        from sensor_msgs.msg import JointState

        self.last_stamp = None  # the newest joint_states stamp [s] (real time: the ROS clock)
        self.first_stamp = None  # the first one this observer saw [s]
        self.node.create_subscription(JointState, "joint_states", self._on_joint_states, SAMPLE_QOS)
        from diagnostic_msgs.msg import DiagnosticArray

        self.statuses: list[str] = []
        self.diagnostics: dict[str, object] = {}  # node name -> its latest DiagnosticStatus
        self.node.create_subscription(String, "driver/status", lambda m: self.statuses.append(m.data), watch_qos)
        self.node.create_subscription(DiagnosticArray, "diagnostics", self._on_diagnostics, 10)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self._run = True
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _on_joint_states(self, m) -> None:
        self.last_stamp = m.header.stamp.sec + m.header.stamp.nanosec * 1e-9
        if self.first_stamp is None:
            self.first_stamp = self.last_stamp

    def run_time(self) -> float:
        """Seconds of samples seen: newest stamp less the first (0 before any; real-time stamps
        carry the ROS clock, lockstep ones simulation time from 0)."""
        return 0.0 if self.last_stamp is None else self.last_stamp - self.first_stamp

    def _spin(self) -> None:
        while self._run:
            self.executor.spin_once(timeout_sec=0.05)

    def _on_diagnostics(self, msg) -> None:
        for st in msg.status:
            self.diagnostics[st.name] = st

    def diag_value(self, node: str, key: str) -> str | None:
        st = self.diagnostics.get(node)
        if st is None:
            return None
        return next((kv.value for kv in st.values if kv.key == key), None)  # type: ignore[attr-defined]

    @property
    def status(self) -> str:
        return self.statuses[-1] if self.statuses else ""

    def call(self, service: str, timeout: float = 10.0) -> tuple[bool, str]:
        """Call a std_srvs/Trigger service; (success, message)."""
        from std_srvs.srv import Trigger

        client = self.node.create_client(Trigger, service)
        try:
            if not client.wait_for_service(timeout_sec=timeout):
                raise AssertionError(f"no service {service}")
            fut = client.call_async(Trigger.Request())
            end = time.monotonic() + timeout
            while not fut.done() and time.monotonic() < end:
                time.sleep(0.01)
            if not fut.done():
                raise AssertionError(f"{service} did not answer")
            res = fut.result()
            return res.success, res.message
        finally:
            self.node.destroy_client(client)

    @property
    def mode(self) -> str:
        return self.modes[-1] if self.modes else ""

    def set_parameter(self, node: str, name: str, value) -> tuple[bool, str]:
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter

        client = self.node.create_client(SetParameters, f"{node}/set_parameters")
        try:
            if not client.wait_for_service(timeout_sec=10.0):
                raise AssertionError(f"no parameter service {node}/set_parameters")
            req = SetParameters.Request()
            req.parameters = [Parameter(name, value=value).to_parameter_msg()]
            fut = client.call_async(req)
            end = time.monotonic() + 10.0
            while not fut.done() and time.monotonic() < end:
                time.sleep(0.01)
            if not fut.done():
                raise AssertionError(f"set_parameters on {node} did not answer")
            res = fut.result().results[0]
            return res.successful, res.reason
        finally:
            self.node.destroy_client(client)

    def get_parameter(self, node: str, name: str):
        from rcl_interfaces.srv import GetParameters
        from rclpy.parameter import parameter_value_to_python

        client = self.node.create_client(GetParameters, f"{node}/get_parameters")
        try:
            if not client.wait_for_service(timeout_sec=10.0):
                raise AssertionError(f"no parameter service {node}/get_parameters")
            fut = client.call_async(GetParameters.Request(names=[name]))
            end = time.monotonic() + 10.0
            while not fut.done() and time.monotonic() < end:
                time.sleep(0.01)
            return parameter_value_to_python(fut.result().values[0])
        finally:
            self.node.destroy_client(client)

    def close(self) -> None:
        import rclpy

        self._run = False
        self.thread.join(timeout=5.0)
        self.node.destroy_node()
        rclpy.shutdown(context=self.ctx)

    def __enter__(self) -> Observer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


@contextlib.contextmanager
def ros_context(*args: str, default: bool = False):
    """rclpy initialized with ``--ros-args ARGS`` in a ROS domain of its own (a fresh Context, or the
    default one with ``default``); shut down and the domain released on the way out."""
    import rclpy
    from rclpy.context import Context

    domain = new_domain()
    ctx = None if default else Context()
    rclpy.init(context=ctx, domain_id=domain, args=["x", "--ros-args", *args])
    try:
        yield ctx
    finally:
        rclpy.shutdown(context=ctx)
        release_domain(domain)
