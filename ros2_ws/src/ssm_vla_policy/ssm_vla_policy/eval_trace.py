"""What the policy saw and answered in each evaluated chain, as digests, to find where two runs part.

Lock-step is meant to make a chain repeat to the tick on any machine. When two runs of one chain end differently,
`ssm-vla eval --trace DIR` in both, then `first_divergence(DIR_A, DIR_B)`, names the first observation or chunk
that differs, and in what (which camera's colour or depth, the joint state, the chunk's actions). Times are taken
from the chain's first subtask start, since one chain's episode starts at a different sim time in each run.

    DIR/seed_<seed>.jsonl: {"t_ns": ..., "kind": "observation"|"chunk", "parts": {part: crc32, ...}}
"""

from __future__ import annotations

import json
import zlib
from pathlib import Path

import numpy as np


def _crc(data) -> int:
    return zlib.crc32(bytes(data))


def observation_parts(msg) -> dict[str, int]:
    """An Observation's parts, each as a crc32: every camera's colour and depth, the joint state, the instruction."""
    parts = {}
    for camera in msg.cameras:
        parts[f"{camera.name}.rgb"] = _crc(camera.rgb.data)
        parts[f"{camera.name}.depth"] = _crc(camera.depth.data)
    state = msg.joint_state
    parts["joint_state"] = _crc(np.asarray([*state.position, *state.velocity], dtype=np.float64).tobytes())
    parts["instruction"] = _crc(msg.instruction.encode())
    return parts


def chunk_parts(msg) -> dict[str, int]:
    """An ActionChunk's parts as crc32s: its actions (float32, as sent) and what they are."""
    return {"actions": _crc(np.asarray(msg.actions, dtype=np.float32).tobytes()),
            "layout": _crc(f"{msg.action_space}/{msg.horizon}/{msg.action_dim}".encode())}


class TraceWriter:
    """One jsonl file per chain under `directory`; records before a chain starts (or after it ends) are dropped."""

    def __init__(self, directory: Path):
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        self._file = None
        self._start_ns: int | None = None
        self._seen: dict[tuple[str, int], dict] = {}  # of this chain: a lock-step re-send delivers a message again

    def start(self, seed: int, start_ns: int) -> None:
        self.end()
        self._file = open(self.directory / f"seed_{seed}.jsonl", "w", encoding="utf-8")  # noqa: SIM115 -- a chain long
        self._start_ns, self._seen = start_ns, {}

    def record(self, kind: str, stamp_ns: int, parts: dict[str, int]) -> None:
        if self._file is None or stamp_ns < self._start_ns:
            return  # not in a chain, or the last episode's message arriving late
        if self._seen.get((kind, stamp_ns)) == parts:
            return  # the same message again (its count depends on the machine's load); a changed one is kept
        self._seen[(kind, stamp_ns)] = parts
        self._file.write(json.dumps({"t_ns": stamp_ns - self._start_ns, "kind": kind, "parts": parts}) + "\n")

    def end(self) -> None:
        if self._file is not None:
            self._file.close()
        self._file, self._start_ns = None, None


def _read(path: Path) -> list[dict]:
    # A chunk and the observation it answers carry one stamp: order by time, then kind, as recorded streams interleave.
    records = [json.loads(line) for line in path.read_text(encoding="utf-8").splitlines() if line.strip()]
    return sorted(records, key=lambda r: (r["t_ns"], r["kind"]))


def first_divergence(a: Path, b: Path) -> str | None:
    """Where the traces of one chain (two seed_<seed>.jsonl files) first differ, in words; None: identical."""
    ra, rb = _read(Path(a)), _read(Path(b))
    for i, (x, y) in enumerate(zip(ra, rb)):
        if (x["t_ns"], x["kind"]) != (y["t_ns"], y["kind"]):
            return (f"record {i + 1}: {x['kind']} at {x['t_ns'] / 1e9:.3f} s in {a}, but {y['kind']} at "
                    f"{y['t_ns'] / 1e9:.3f} s in {b}")
        differ = sorted(k for k in {*x["parts"], *y["parts"]} if x["parts"].get(k) != y["parts"].get(k))
        if differ:
            return f"record {i + 1}: the {x['kind']} at {x['t_ns'] / 1e9:.3f} s differs in {', '.join(differ)}"
    if len(ra) != len(rb):
        shorter = a if len(ra) < len(rb) else b
        return f"identical for {min(len(ra), len(rb))} records, then {shorter} ends ({len(ra)} against {len(rb)})"
    return None


def compare_trace_dirs(a: Path, b: Path) -> dict[str, str | None]:
    """first_divergence for every chain traced in both directories: {file name: words or None}."""
    names = sorted({p.name for p in Path(a).glob("seed_*.jsonl")} & {p.name for p in Path(b).glob("seed_*.jsonl")})
    if not names:
        raise FileNotFoundError(f"no chain traced in both {a} and {b} (seed_<seed>.jsonl files)")
    return {name: first_divergence(Path(a) / name, Path(b) / name) for name in names}
