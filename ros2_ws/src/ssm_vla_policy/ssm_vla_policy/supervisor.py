"""Runs a set of processes as one unit: start in order, watch, report deaths, stop cleanly.

This is the pip environment's stand-in for `ros2 launch`. ROS-free: it only starts executables.
Each child's output goes to a log file and, prefixed with its name, to our stderr; the last lines
are kept so a death can be reported with its cause.
"""

from __future__ import annotations

import contextlib
import ctypes
import signal
import subprocess
import threading
import time
from collections import Counter, deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TextIO

_PR_SET_PDEATHSIG = 1


@dataclass(frozen=True)
class ProcessSpec:
    name: str
    argv: Sequence[str]
    required: bool = True
    env: dict[str, str] | None = None  # None: inherit ours


@dataclass(frozen=True)
class ProcessExit:
    name: str
    returncode: int
    last_lines: tuple[str, ...]

    def describe(self) -> str:
        if self.returncode < 0:
            how = f"was killed by {signal.Signals(-self.returncode).name}"
        else:
            how = f"exited with code {self.returncode}"
        tail = "\n".join(f"    {line}" for line in self.last_lines) or "    (no output)"
        return f"node '{self.name}' {how}; last log lines:\n{tail}"


@dataclass
class RunResult:
    reason: str  # "duration", "signal", "exit" (a required process ended)
    exits: list[ProcessExit] = field(default_factory=list)  # unexpected exits, in the order seen
    returncodes: dict[str, int] = field(default_factory=dict)  # every process's final code

    @property
    def ok(self) -> bool:
        return not self.exits


def _die_with_parent() -> None:
    # Children must not outlive a supervisor that was killed: ask the kernel to SIGTERM them.
    libc = ctypes.CDLL(None, use_errno=True)
    libc.prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)


class _Child:
    def __init__(self, spec: ProcessSpec, log_dir: Path, echo: TextIO | None, tail_lines: int, log_name: str = ""):
        self.spec = spec
        self.tail: deque[str] = deque(maxlen=tail_lines)
        self.log_path = log_dir / f"{log_name or spec.name}.log"
        self._echo = echo
        self._echo_lock = threading.Lock()
        self.proc = subprocess.Popen(
            list(spec.argv),
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            env=spec.env,
            start_new_session=True,  # a terminal's Ctrl-C reaches only us; we stop children in order
            preexec_fn=_die_with_parent,
            text=True,
            errors="replace",
            bufsize=1,
        )
        self._reader = threading.Thread(target=self._pump, name=f"log-{spec.name}", daemon=True)
        self._reader.start()

    def _pump(self) -> None:
        with open(self.log_path, "w", encoding="utf-8") as log:
            for line in self.proc.stdout:
                line = line.rstrip("\n")
                self.tail.append(line)
                log.write(line + "\n")
                log.flush()
                if self._echo is not None:
                    with self._echo_lock:
                        print(f"[{self.spec.name}] {line}", file=self._echo, flush=True)

    def finish_output(self, timeout_s: float = 2.0) -> None:
        self._reader.join(timeout_s)

    def exit_record(self) -> ProcessExit:
        self.finish_output()
        return ProcessExit(self.spec.name, self.proc.returncode, tuple(self.tail))


class Supervisor:
    """Start `specs` in order; `run()` blocks until a duration ends, a signal, or a required exit."""

    def __init__(
        self,
        specs: Sequence[ProcessSpec],
        log_dir: str | Path,
        echo: TextIO | None = None,
        tail_lines: int = 20,
        stop_timeout_s: float = 5.0,
        poll_s: float = 0.05,
    ):
        names = [s.name for s in specs]
        if len(set(names)) != len(names):
            raise ValueError(f"process names must be unique, got {names}")
        self._specs = list(specs)
        self._log_dir = Path(log_dir)
        self._echo = echo
        self._tail_lines = tail_lines
        self._stop_timeout_s = stop_timeout_s
        self._poll_s = poll_s
        self._children: list[_Child] = []
        self._restarts: Counter[str] = Counter()  # per name, for the restarted child's log file
        self._stop_requested = threading.Event()

    @property
    def log_dir(self) -> Path:
        return self._log_dir

    def pids(self) -> dict[str, int]:
        return {c.spec.name: c.proc.pid for c in self._children}

    def alive(self) -> dict[str, bool]:
        """Whether each process (the newest of a restarted one) is still running."""
        return {c.spec.name: c.proc.poll() is None for c in self._children}

    def request_stop(self) -> None:
        """Ask `run()` to stop everything (safe from signal handlers and other threads)."""
        self._stop_requested.set()

    def start(self) -> None:
        self._log_dir.mkdir(parents=True, exist_ok=True)
        for spec in self._specs:
            self._children.append(_Child(spec, self._log_dir, self._echo, self._tail_lines))

    def restart(self, name: str) -> int:
        """SIGKILL one child (as a crash would) and start it again with the same command; its new pid. Its log
        goes on in a second file (`<name>.1.log`, ...). A required child should be marked not required by who
        restarts it: `run()` stops everything when a required one ends."""
        index = next((i for i, c in enumerate(self._children) if c.spec.name == name), None)
        if index is None:
            raise KeyError(f"no process {name!r}; running: {', '.join(c.spec.name for c in self._children)}")
        old = self._children[index]
        if old.proc.poll() is None:
            old.proc.kill()
            old.proc.wait(5.0)
        old.finish_output()
        self._restarts[name] += 1
        child = _Child(old.spec, self._log_dir, self._echo, self._tail_lines, f"{name}.{self._restarts[name]}")
        self._children[index] = child
        return child.proc.pid

    def stop(self) -> dict[str, int]:
        """SIGINT every running child (newest first), then SIGTERM, then SIGKILL stragglers."""
        running = [c for c in reversed(self._children) if c.proc.poll() is None]
        for sig, wait_s in ((signal.SIGINT, self._stop_timeout_s), (signal.SIGTERM, 2.0), (signal.SIGKILL, 2.0)):
            for child in running:
                if child.proc.poll() is None:
                    child.proc.send_signal(sig)
            deadline = time.monotonic() + wait_s
            for child in running:
                with contextlib.suppress(subprocess.TimeoutExpired):
                    child.proc.wait(max(0.0, deadline - time.monotonic()))
            running = [c for c in running if c.proc.poll() is None]
            if not running:
                break
        for child in self._children:
            child.finish_output()
        return {c.spec.name: c.proc.returncode for c in self._children}

    def run(self, duration_s: float | None = None, handle_signals: bool = True) -> RunResult:
        """Start (if not started), supervise, and stop. Returns why it stopped and who died."""
        previous = {}
        if handle_signals and threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                previous[sig] = signal.signal(sig, lambda *_: self.request_stop())
        try:
            if not self._children:
                self.start()
            result = self._watch(duration_s)
        finally:
            result_codes = self.stop()
            for sig, handler in previous.items():
                signal.signal(sig, handler)
        result.returncodes = result_codes
        return result

    def _watch(self, duration_s: float | None) -> RunResult:
        deadline = None if duration_s is None else time.monotonic() + duration_s
        exits: list[ProcessExit] = []
        reported: set[str] = set()
        while True:
            for child in self._children:
                if child.spec.name not in reported and child.proc.poll() is not None:
                    reported.add(child.spec.name)
                    exits.append(child.exit_record())
                    if child.spec.required:
                        return RunResult("exit", exits)
            if self._stop_requested.is_set():
                return RunResult("signal", exits)
            if deadline is not None and time.monotonic() >= deadline:
                return RunResult("duration", exits)
            self._stop_requested.wait(self._poll_s)
