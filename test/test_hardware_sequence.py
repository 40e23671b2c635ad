"""README's "Running against a real bridge", run as written against the emulated bridge (issue 13).

Findings: with ``backend:=serial`` the graph swung up before homing (``autostart`` defaulted to
true), so the README's ``driver/home`` was refused ("the motor is driven"); and on the linear rig
over the emulated link the sequence did not get through ("no valid reply ... 3 tries of 3.0 ms":
a loaded host stalls a reply for tens of ms now and then). Here the commands are read from
README.md's code block and run one after the other (the rig and the device are the only
substitutions), with the emulator started as the README says: nothing moves before ``start``
(the emulator reports when the motor first got u != 0), it balances after, ``driver/estop``
stops it.
"""

from __future__ import annotations

import re
import shlex
import time
from pathlib import Path

import pytest
from conftest import REPO, run_module
from graph_helpers import Graph, Observer, wait_for

#: supervisor/mode texts in which the motor is driven by the supervisor
MOVING = ("swingup", "catch", "balance", "fallen")


def readme_commands() -> tuple[list[str], list[str], list[list[str]]]:
    """(emulator, graph, [trigger ...]) argument lists from README.md's "Running against a real bridge"."""
    text = (REPO / "README.md").read_text()
    section = text[text.index("**Running against a real bridge.**") : text.index("## The rigs")]
    block = section[section.index("```bash") + len("```bash") : section.index("```", section.index("```bash") + 7)]
    lines = [shlex.split(line.split("#", 1)[0]) for line in block.splitlines()]
    commands = [words[3:] for words in lines if words[:3] == ["python", "-m", "pendulum_ros"]]
    emulator = re.search(r"`python -m pendulum_ros (bridge_emulator [^`]*)`", section)
    assert emulator, "README: no bridge_emulator command"
    graph, triggers = commands[0], commands[1:]
    assert graph[0] == "supervisor" and all(t[0] == "trigger" for t in triggers), commands
    return shlex.split(emulator.group(1)), graph, triggers


def _substitute(args: list[str], system: str, device: Path) -> list[str]:
    out = []
    for a in args:
        a = re.sub(r"^system:=\w+$", f"system:={system}", a)
        a = re.sub(r"^device:=\S+$", f"device:={device}", a)
        out.append(str(device) if a == "/tmp/ttyRIG" else a)
    if "--system" in out:
        out[out.index("--system") + 1] = system
    return out


def _emulator_first_move(log: Path) -> float | None:
    """When the emulated motor first got u != 0 (monotonic s), from the emulator's last line."""
    m = re.search(r"first u != 0 at monotonic ([0-9.]+) s", log.read_text())
    if m:
        return float(m.group(1))
    assert "never u != 0" in log.read_text(), log.read_text()
    return None


@pytest.mark.timeout(240)
@pytest.mark.parametrize("system", ["linear", "rotary"])
def test_readme_sequence_against_the_emulated_bridge(tmp_path: Path, system: str, figure) -> None:
    emulator, graph_args, triggers = readme_commands()
    device = tmp_path / "ttyRIG"
    answers: list[str] = []
    with Graph(tmp_path) as g:
        bridge = g.start("bridge", *_substitute(emulator, system, device))
        wait_for(device.exists, 60, "the emulator's link")
        graph = g.start("graph", *_substitute(graph_args, system, device))
        with Observer(g.domain) as obs:
            wait_for(lambda: obs.status and obs.mode, 120, "driver/status and supervisor/mode")
            time.sleep(1.0)  # the graph runs on its own for a while: it must not move
            unarmed = (obs.status, obs.mode)
            t_start = None
            for args in triggers:
                if args[1] == "start":
                    t_start = time.monotonic()
                if args[1] == "driver/estop":  # "any time": once it balances
                    wait_for(lambda: obs.mode.startswith("balance"), 90, f"{system}: balance after start")
                    t_balance = time.monotonic()
                res = run_module(*args, env=g.env, timeout=60)
                answers.append(res.stdout.strip())
                assert res.returncode == 0 and res.stdout.startswith("ok:"), (args, res.stdout, res.stderr)
            # latched (its first reason is kept: the linear rig may have hit its travel limit after a fall)
            wait_for(lambda: obs.status.startswith("estop: "), 10, "the e-stop latched")
            modes, stopped = list(obs.modes), obs.status
        graph.stop()
        assert bridge.stop() == 0
    first_move = _emulator_first_move(bridge.log_path)
    report = next(line for line in graph.log_path.read_text().splitlines() if line.startswith("driver: "))
    assert unarmed[0] == ("not homed" if system == "linear" else "ok"), unarmed
    assert not unarmed[1].startswith(MOVING), unarmed
    assert t_start is not None and first_move is not None and first_move > t_start  # nothing moved before start
    before = modes[: next(i for i, m in enumerate(modes) if m.startswith("swingup"))]
    assert not any(m.startswith(MOVING) for m in before), modes
    assert " 0 backend errors" in report, report
    counters = re.search(r"backend: (.*?)(;|$)", report).group(1)
    figure(
        f"{system}: README sequence as written over the emulated bridge: before start driver/status "
        f"'{unarmed[0]}', mode '{unarmed[1]}'; first u != 0 at the bridge {(first_move - t_start) * 1e3:.0f} ms "
        f"after `trigger start` was run; balance {t_balance - t_start:.1f} s after it; answers {answers}; "
        f"then driver/status '{stopped}'; "
        f"driver: 0 backend errors, {counters}"
    )
