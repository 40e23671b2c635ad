"""Every boundary validates: a table of bad inputs, each refused with one line, none a traceback.

CLI numbers (in-process through each tool's ``main(argv)``), rig YAML values (through ``design``),
runtime parameters of the supervisor (in-process, a named refusal), node start-up parameters (a
few processes, started together), and ``--help`` of every node (in-process: parameters printed,
exit 0, no ROS context). The count is printed under "measured figures".
"""

from __future__ import annotations

import copy
import math
import sys

import numpy as np
import pytest
import yaml
from conftest import FIGURES, REPO
from graph_helpers import Graph, ros_context

from pendulum_ros.cli import bench, demo, design, experiment, simulate
from pendulum_ros.cli.common import run_tool
from pendulum_ros.params import default_config

TALLY = {"refused": 0, "tracebacks": 0}


@pytest.fixture(scope="module", autouse=True)
def _measured():
    yield
    if TALLY["refused"]:
        FIGURES.append(
            f"test_bad_inputs: {TALLY['refused']} bad inputs refused with one line, {TALLY['tracebacks']} tracebacks"
        )


def _one_line_refusal(rc, out: str, err: str, *words: str) -> None:
    """Nonzero exit, nothing on stdout, exactly one line on stderr naming the input; counted."""
    if "Traceback" in err:
        TALLY["tracebacks"] += 1
    assert "Traceback" not in err, err
    assert rc not in (0, None), (rc, out, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    for w in words:
        assert w in lines[0], (w, lines[0])
    assert out == "", out
    TALLY["refused"] += 1


def _call(main, argv, capsys):
    try:
        rc = main(list(argv))
    except SystemExit as exc:
        rc = exc.code
    out, err = capsys.readouterr()
    return rc, out, err


# ------------------------------------------------------------------ CLI numbers

SIMULATE = [
    (["--duration", "nan"], "--duration"),
    (["--duration", "inf"], "--duration"),
    (["--duration", "-5"], "--duration must be in"),
    (["--duration", "4000"], "--duration"),
    (["--duration", "1e-9"], "--duration must be at least one sample period"),
    (["--step", "nan@1"], "--step VALUE"),
    (["--step", "0.1@nan"], "--step T"),
    (["--step", "0.1@-1"], "--step T"),
    (["--step", "1000@3"], "--step VALUE"),
    (["--step", "fast@3"], "--step VALUE must be a number"),
    (["--sine", "1,inf@1"], "--sine FREQ"),
    (["--sine", "0.1,-5@1"], "--sine FREQ"),
    (["--sine", "nan,1@1"], "--sine AMP"),
    (["--sine", "10,1@1"], "--sine AMP"),
    (["--sine", "0.1@1"], "AMP,FREQ@T"),
    (["--disturbance", "nan@1"], "--disturbance IMPULSE"),
    (["--disturbance", "1e9@1"], "--disturbance IMPULSE"),
    (["--disturbance", "1@inf"], "--disturbance T"),
    (["--swap", "lqr@inf"], "--swap T"),
    (["--u-max", "nan"], "--u-max"),
    (["--u-max", "-1"], "--u-max"),
    (["--u-max", "0"], "--u-max"),
    (["--u-max", "2"], "--u-max"),
    (["--sine-frequency", "-5"], "--sine-frequency"),
    (["--sine-frequency", "inf"], "--sine-frequency"),
    (["--seed", "-1"], "--seed"),
    (["--seed", "1.5"], "--seed must be an integer"),
]


@pytest.mark.parametrize("args,words", SIMULATE, ids=[" ".join(a) for a, _w in SIMULATE])
def test_simulate_refuses_a_bad_number_in_one_line(args, words, capsys) -> None:
    _one_line_refusal(*_call(simulate.main, ["--system", "linear", *args], capsys), words)


def test_simulate_checks_an_existing_out_before_running(tmp_path, capsys) -> None:
    (tmp_path / "run").mkdir()
    rc, out, err = _call(
        simulate.main, ["--system", "rotary", "--duration", "600", "--out", str(tmp_path / "run")], capsys
    )
    # refused before the run: no summary line was printed (10 minutes of rig time would take a while)
    _one_line_refusal(rc, out, err, "--out", "refusing to overwrite")


EXPERIMENT = [
    (["--backend", "serial"], "--backend serial", "nothing recorded"),
    (["--duration", "nan"], "--duration"),
    (["--duration", "0"], "--duration"),
    (["--duration", "1e-9"], "--duration must be at least one sample period"),
    (["--amplitude", "inf"], "--amplitude"),
    (["--amplitude", "0.9"], "--amplitude"),
    (["--seed", "nan"], "--seed"),
]


@pytest.mark.parametrize("args,words", [(a, w) for a, *w in EXPERIMENT], ids=[" ".join(a) for a, *_w in EXPERIMENT])
def test_experiment_refuses_in_one_line_and_records_nothing(args, words, tmp_path, capsys) -> None:
    out_dir = tmp_path / "bag"
    argv = ["--system", "linear", "--kind", "step", "--out", str(out_dir), *args]
    _one_line_refusal(*_call(experiment.main, argv, capsys), *words)
    assert not out_dir.exists()


def test_experiment_checks_an_existing_out_before_running(tmp_path, capsys) -> None:
    (tmp_path / "bag").mkdir()
    argv = ["--system", "linear", "--kind", "chirp", "--duration", "600", "--out", str(tmp_path / "bag")]
    _one_line_refusal(*_call(experiment.main, argv, capsys), "--out", "refusing to overwrite")


OTHER_TOOLS = [
    (demo.main, ["--duration", "nan"], "--duration"),
    (demo.main, ["--duration", "1"], "--duration"),
    (bench.main, ["--runs", "0"], "--runs"),
    (bench.main, ["--duration", "nan"], "--duration"),
    (bench.main, ["--domain", "999"], "--domain"),
]


@pytest.mark.parametrize(
    "main,args,words", OTHER_TOOLS, ids=[f"{m.__module__} {' '.join(a)}" for m, a, _w in OTHER_TOOLS]
)
def test_other_tools_refuse_a_bad_number_in_one_line(main, args, words, capsys) -> None:
    _one_line_refusal(*_call(main, args, capsys), words)


def test_a_numerical_failure_is_one_line_exit_1(capsys) -> None:
    def body() -> int:
        raise np.linalg.LinAlgError("Failed to find a finite solution.\nSecond line of detail")

    rc = run_tool(body)
    out, err = capsys.readouterr()
    _one_line_refusal(rc, out, err, "numerical failure (LinAlgError)", "finite solution")
    assert rc == 1


# ------------------------------------------------------------------ rig YAML values

YAML = [
    # (system, dotted key, value, words)
    ("linear", "input_limit", 1e9, "input_limit"),
    ("linear", "input_limit", 1.5, "input_limit"),
    ("linear", "travel_limit", 1e300, "travel_limit"),
    ("linear", "travel_limit", 20.0, "travel_limit"),
    ("rotary", "travel_limit", 100.0, "travel_limit"),
    ("linear", "sample_period", 1e6, "sample_period"),
    ("rotary", "sample_period", 1e-6, "sample_period"),
    ("linear", "sample_period", math.nan, "sample_period"),
    ("linear", "lqr.R", 1e300, "lqr.R"),
    ("rotary", "lqr.conservative_R", 1e-9, "lqr.conservative_R"),
    ("linear", "lqr.Q", [1.0, 6.0, 1.0, 4.0, 1e9], "lqr.Q"),
    ("rotary", "lqr.conservative_Q", [1.0, 1.0, 1.0, math.inf, 1.0], "lqr.conservative_Q"),
    ("linear", "estimator.kalman_Q", [1e9, 0.0, 1.0, 0.0], "estimator.kalman_Q"),
    ("linear", "estimator.kalman_R", [1e-20, 1e-7], "estimator.kalman_R"),
    ("rotary", "estimator.kalman_R", [1e9, 1e-6], "estimator.kalman_R"),
]


def _rig_yaml(tmp_path, system: str, dotted: str, value) -> str:
    doc = yaml.safe_load(default_config(system).read_text())
    node = doc["/**"]["ros__parameters"]
    *path, last = dotted.split(".")
    for key in path:
        node = node[key]
    node[last] = copy.deepcopy(value)
    out = tmp_path / "rig.yaml"
    out.write_text(yaml.safe_dump(doc))
    return str(out)


@pytest.mark.parametrize("system,key,value,words", YAML, ids=[f"{s}-{k}={v}" for s, k, v, _w in YAML])
def test_design_refuses_an_implausible_rig_value_in_one_line(system, key, value, words, tmp_path, capsys) -> None:
    path = _rig_yaml(tmp_path, system, key, value)
    rc, out, err = _call(design.main, ["--system", system, "--config", path], capsys)
    _one_line_refusal(rc, out, err, f"{path}: key '{words}")
    assert rc == 2


# ------------------------------------------------------------------ runtime parameters

RUNTIME = [
    ("reference", 1000.0),
    ("reference", 0.6),  # beyond half the linear rig's 1 m of travel
    ("reference", -0.75),
    ("reference", math.nan),
    ("reference", math.inf),
    ("controller_timeout", 0.0),
    ("controller_timeout", 1e-5),
    ("controller_timeout", math.inf),
    ("driver_timeout", 0.0),
    ("driver_timeout", math.nan),
    ("active_controller", "pid"),
]


@pytest.fixture(scope="module")
def supervisor_node():
    from pendulum_ros.nodes.supervisor import SupervisorNode

    with ros_context("-p", "system:=linear") as ctx:
        node = SupervisorNode(context=ctx)
        try:
            yield node
        finally:
            node.destroy_node()


@pytest.mark.parametrize("name,value", RUNTIME, ids=[f"{n}={v}" for n, v in RUNTIME])
def test_a_bad_runtime_parameter_is_refused_with_a_named_reason(supervisor_node, name, value) -> None:
    from rclpy.parameter import Parameter

    before = supervisor_node.get_parameter(name).value
    [result] = supervisor_node.set_parameters([Parameter(name, value=value)])
    assert not result.successful
    assert name in result.reason and "\n" not in result.reason, result.reason
    assert supervisor_node.get_parameter(name).value == before
    assert supervisor_node.loop.reference == 0.0 and supervisor_node.loop.controller_timeout == pytest.approx(0.0008)
    TALLY["refused"] += 1


def test_a_good_runtime_reference_is_still_taken(supervisor_node) -> None:
    from rclpy.parameter import Parameter

    [result] = supervisor_node.set_parameters([Parameter("reference", value=0.3)])
    try:
        assert result.successful and supervisor_node.loop.reference == 0.3
    finally:
        supervisor_node.set_parameters([Parameter("reference", value=0.0)])


START = [
    ("reference_steps:=['50@3']", "parameter 'reference_steps'"),
    ("reference_steps:=['0.1@-2']", "parameter 'reference_steps'"),
    ("reference:=1000.0", "parameter 'reference'"),
    ("controller_timeout:=0.0", "parameter 'controller_timeout'"),
]


@pytest.mark.parametrize("arg,words", START, ids=[a for a, _w in START])
def test_a_bad_start_parameter_of_the_supervisor_is_one_error(arg, words) -> None:
    from pendulum_ros.nodes.supervisor import SupervisorNode

    with ros_context("-p", "system:=linear", "-p", arg) as ctx, pytest.raises(ValueError) as err:
        SupervisorNode(context=ctx)
    assert words in str(err.value) and "\n" not in str(err.value)
    TALLY["refused"] += 1


# ------------------------------------------------------------------ node start-up (processes)

PROCESSES = [
    ("supervisor", "duration:=2", "parameter 'duration': must be of type"),
    ("driver", "duration:=-5.0", "parameter 'duration'"),
    ("supervisor", "system:=3", "parameter 'system': must be of type string"),
    ("estimator", "config:=5", "parameter 'config': must be of type string"),
    ("supervisor", "reference_steps:=['50@3']", "parameter 'reference_steps'"),
    ("lqr_controller", "travel_limit:=1e300", "travel_limit"),
]


@pytest.mark.timeout(120)
def test_bad_start_parameters_of_the_node_processes_are_one_line_exit_2(tmp_path) -> None:
    with Graph(tmp_path) as g:
        procs = [
            (g.start(f"p{i}", node, "--ros-args", "-p", "lockstep:=true", "-p", arg), words)
            for i, (node, arg, words) in enumerate(PROCESSES)
        ]
        for proc, words in procs:
            rc = proc.wait(timeout=90)
            text = proc.output()
            _one_line_refusal(rc, "", text, words)
            assert rc == 2


# ------------------------------------------------------------------ --help

HELP = [
    ("supervisor", "pendulum_ros.nodes.graph", "run_graph", ("reference_steps", "controller_timeout", "record")),
    ("driver", "pendulum_ros.nodes.driver", "main", ("travel_margin", "watchdog_periods", "backend")),
    ("estimator", "pendulum_ros.nodes.estimator", "main", ("kind", "thread_priority")),
    ("lqr_controller", "pendulum_ros.nodes.controllers", "main_lqr", ("weights", "system")),
    ("dynamic_controller", "pendulum_ros.nodes.controllers", "main_dynamic", ("config", "cpu_affinity")),
    ("recorder", "pendulum_ros.nodes.recorder", "main", ("flush_period", "topics")),
]


@pytest.mark.parametrize("name,module,func,names", HELP, ids=[h[0] for h in HELP])
@pytest.mark.parametrize("flag", ["--help", "-h"])
def test_help_prints_the_parameters_and_starts_nothing(name, module, func, names, flag, capsys, monkeypatch) -> None:
    import importlib

    import rclpy

    monkeypatch.setattr(sys, "argv", [f"pendulum_ros {name}"])
    main = getattr(importlib.import_module(module), func)
    rc, out, err = _call(main, [flag], capsys)
    assert rc == 0 and err == "", err
    assert out.startswith(f"usage: pendulum_ros {name} ")
    for n in names:
        assert f"\n  {n} (" in out, n
    assert "default" in out and "range" in out
    assert not rclpy.ok()  # no ROS context was created


def test_help_of_the_supervisor_names_ranges_and_runtime_changes(capsys, monkeypatch) -> None:
    from pendulum_ros.nodes.graph import run_graph

    _rc, out, _err = _call(run_graph, ["--help"], capsys)
    line = next(ln for ln in out.splitlines() if ln.startswith("  reference ("))
    assert "writable at run time" in line and "[-0.5, 0.5] (linear)" in line and "(rotary)" in line
    line = next(ln for ln in out.splitlines() if ln.startswith("  controller_timeout ("))
    assert "5 (lockstep)" in line and "[0.0005, 60] (linear)" in line


@pytest.mark.timeout(60)
def test_help_as_a_process_exits_0_at_once() -> None:
    import subprocess

    from pendulum_ros.perf.processes import pendulum_ros_command

    res = subprocess.run(
        pendulum_ros_command(["supervisor", "--help"]), capture_output=True, text=True, timeout=45, cwd=REPO
    )
    assert res.returncode == 0 and res.stderr == "", res.stderr
    assert "controller_timeout" in res.stdout and "supervisor:" not in res.stdout.splitlines()[-1]


CORE = [
    ({"reference": 0.51}, "parameter 'reference'"),
    ({"reference_steps": ((3.0, 50.0),)}, "parameter 'reference_steps': 50.0@3.0"),
    ({"reference_steps": ((-1.0, 0.1),)}, "parameter 'reference_steps'"),
    ({"controller_timeout": 0.0}, "parameter 'controller_timeout': must be at least 0.5 sample periods"),
]


@pytest.mark.parametrize("fields,words", CORE, ids=[str(f) for f, _w in CORE])
def test_the_core_supervisor_loop_refuses_a_config_beyond_the_rig(linear_rig, fields, words) -> None:
    from pendulum_ros.loop.supervision import SupervisorConfig, SupervisorLoop

    with pytest.raises(ValueError) as err:
        SupervisorLoop(linear_rig, SupervisorConfig(**fields))
    assert str(err.value).startswith(words) and "\n" not in str(err.value)
    TALLY["refused"] += 1
    # the limits themselves are accepted
    SupervisorLoop(linear_rig, SupervisorConfig(reference=-0.5, reference_steps=((0.0, 0.5),), controller_timeout=5e-4))
