"""The supervisor that stands in for `ros2 launch`: ordered start, death reports, clean stop."""

from __future__ import annotations

import os
import signal
import sys
import textwrap
import threading
import time

import pytest

from ssm_vla_policy.supervisor import ProcessSpec, Supervisor

# A well-behaved node: says it is up, ends with code 0 on SIGINT.
POLITE = textwrap.dedent("""
    import signal, sys, time
    signal.signal(signal.SIGINT, lambda *_: sys.exit(0))
    print("up", flush=True)
    while True:
        time.sleep(0.05)
""")
# Ignores SIGINT: only escalation stops it.
STUBBORN = textwrap.dedent("""
    import signal, time
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    print("up", flush=True)
    while True:
        time.sleep(0.05)
""")


def python(code: str) -> list[str]:
    return [sys.executable, "-c", code]


def crasher(code: int, lines: int = 3, after_s: float = 0.3) -> list[str]:
    return python(f"import sys, time\nfor i in range({lines}): print('line', i, flush=True)\n"
                  f"time.sleep({after_s})\nprint('fatal: simulated fault', flush=True)\nsys.exit({code})")


def alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as stat:
            return stat.read().split(") ", 1)[1][0] != "Z"
    except FileNotFoundError:
        return False


def test_runs_for_the_duration_then_stops_everything_with_sigint(tmp_path):
    sup = Supervisor([ProcessSpec("a", python(POLITE)), ProcessSpec("b", python(POLITE))], tmp_path)
    result = sup.run(duration_s=1.0, handle_signals=False)
    assert result.reason == "duration" and result.ok
    assert result.returncodes == {"a": 0, "b": 0}


def test_each_process_output_lands_in_its_own_log_file(tmp_path):
    sup = Supervisor([ProcessSpec("a", python(POLITE))], tmp_path)
    sup.run(duration_s=1.0, handle_signals=False)
    assert (tmp_path / "a.log").read_text().splitlines()[0] == "up"


def test_a_required_process_that_dies_stops_the_rest_and_is_reported(tmp_path):
    sup = Supervisor([ProcessSpec("steady", python(POLITE)), ProcessSpec("executor", crasher(3))], tmp_path)
    result = sup.run(duration_s=30, handle_signals=False)
    assert result.reason == "exit" and not result.ok
    (death,) = result.exits
    assert death.name == "executor" and death.returncode == 3
    assert death.last_lines[-1] == "fatal: simulated fault"
    report = death.describe()
    assert "node 'executor' exited with code 3" in report and "fatal: simulated fault" in report
    assert result.returncodes["steady"] == 0


def test_a_death_by_signal_is_named(tmp_path):
    sup = Supervisor([ProcessSpec("victim", python(POLITE))], tmp_path)
    sup.start()
    time.sleep(0.5)
    os.kill(sup.pids()["victim"], signal.SIGKILL)
    result = sup.run(duration_s=30, handle_signals=False)
    assert "was killed by SIGKILL" in result.exits[0].describe()


def test_the_report_keeps_only_the_last_lines(tmp_path):
    sup = Supervisor([ProcessSpec("chatty", crasher(1, lines=50))], tmp_path, tail_lines=5)
    result = sup.run(duration_s=30, handle_signals=False)
    assert result.exits[0].last_lines == ("line 46", "line 47", "line 48", "line 49", "fatal: simulated fault")


def test_an_optional_process_may_end_without_stopping_the_graph(tmp_path):
    sup = Supervisor([ProcessSpec("main", python(POLITE)), ProcessSpec("oneshot", crasher(0), required=False)], tmp_path)
    result = sup.run(duration_s=1.5, handle_signals=False)
    assert result.reason == "duration"
    assert [e.name for e in result.exits] == ["oneshot"]
    assert result.returncodes == {"main": 0, "oneshot": 0}


def test_a_process_ignoring_sigint_is_escalated_and_ends(tmp_path):
    sup = Supervisor([ProcessSpec("stubborn", python(STUBBORN))], tmp_path, stop_timeout_s=0.5)
    started = time.monotonic()
    result = sup.run(duration_s=0.5, handle_signals=False)
    assert result.returncodes["stubborn"] == -signal.SIGTERM
    assert time.monotonic() - started < 10


def test_request_stop_from_another_thread_ends_the_run(tmp_path):
    sup = Supervisor([ProcessSpec("a", python(POLITE))], tmp_path)
    threading.Timer(0.5, sup.request_stop).start()
    result = sup.run(duration_s=None, handle_signals=False)
    assert result.reason == "signal" and result.returncodes == {"a": 0}


def test_duplicate_names_are_refused(tmp_path):
    with pytest.raises(ValueError, match="unique"):
        Supervisor([ProcessSpec("a", python(POLITE)), ProcessSpec("a", python(POLITE))], tmp_path)


def test_children_die_when_the_supervisor_is_killed(tmp_path, processes):
    script = textwrap.dedent(f"""
        import sys, time
        from ssm_vla_policy.supervisor import ProcessSpec, Supervisor
        sup = Supervisor([ProcessSpec("child", [sys.executable, "-c", {POLITE!r}])], {str(tmp_path)!r})
        sup.start()
        print(sup.pids()["child"], flush=True)
        time.sleep(60)
    """)
    parent = processes.start([sys.executable, "-c", script])
    child_pid = int(parent.stdout.readline())
    assert alive(child_pid)
    parent.kill()
    parent.wait(10)
    deadline = time.monotonic() + 10
    while alive(child_pid) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not alive(child_pid)


def test_a_restarted_process_is_killed_and_runs_again_with_a_log_of_its_own(tmp_path):
    supervisor = Supervisor([ProcessSpec("node", python(POLITE), required=False)], tmp_path)
    supervisor.start()
    try:
        old = supervisor.pids()["node"]
        time.sleep(0.5)
        new = supervisor.restart("node")
        assert new != old and supervisor.pids()["node"] == new
        time.sleep(0.5)
        assert supervisor.alive() == {"node": True}
        with pytest.raises(OSError):
            os.kill(old, 0)  # the old one is gone
        assert (tmp_path / "node.log").read_text().startswith("up")
        assert (tmp_path / "node.1.log").read_text().startswith("up")
        with pytest.raises(KeyError, match="no process"):
            supervisor.restart("other")
    finally:
        supervisor.stop()
