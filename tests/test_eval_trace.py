"""eval_trace: digests of what the policy saw and answered, per chain, and where two runs first part."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest
from ssm_vla_policy.eval_trace import (
    TraceWriter,
    chunk_parts,
    compare_trace_dirs,
    first_divergence,
    observation_parts,
)

TOOL = Path(__file__).resolve().parents[1] / "tools" / "experiments" / "trace_diff.py"


def observation(rgb=b"\x01\x02", depth=b"\x03", position=(0.1, 0.2), instruction="open the drawer"):
    camera = SimpleNamespace(name="scene", rgb=SimpleNamespace(data=rgb), depth=SimpleNamespace(data=depth))
    state = SimpleNamespace(position=list(position), velocity=[0.0] * len(position))
    return SimpleNamespace(cameras=[camera], joint_state=state, instruction=instruction)


def chunk(actions=(0.1, 0.2)):
    return SimpleNamespace(actions=list(actions), action_space="ee_delta@1", horizon=1, action_dim=2)


def test_an_observation_digest_changes_in_the_part_that_changed_only():
    base, moved = observation_parts(observation()), observation_parts(observation(position=(0.1, 0.25)))
    assert base == observation_parts(observation())
    assert {k for k in base if base[k] != moved[k]} == {"joint_state"}
    recoloured = observation_parts(observation(rgb=b"\x01\x03"))
    assert {k for k in base if base[k] != recoloured[k]} == {"scene.rgb"}


def test_a_chunk_digest_follows_its_actions_as_float32():
    assert chunk_parts(chunk()) == chunk_parts(chunk((0.1 + 1e-12, 0.2)))  # the same float32 on the wire
    assert chunk_parts(chunk())["actions"] != chunk_parts(chunk((0.1, 0.3)))["actions"]


def write_trace(directory: Path, records, seed=7, start_ns=5_000_000_000):
    writer = TraceWriter(directory)
    writer.record("chunk", start_ns + 1, {"actions": 0})  # before the chain: not kept
    writer.start(seed, start_ns)
    writer.record("observation", start_ns - 1, {"scene.rgb": 0})  # the last episode's, arriving late: not kept
    for t_ns, kind, parts in records:
        writer.record(kind, start_ns + t_ns, parts)
    writer.end()
    writer.record("chunk", start_ns + 99, {"actions": 0})  # after it: not kept
    return directory / f"seed_{seed}.jsonl"


def test_a_chain_s_trace_keeps_its_own_records_with_times_from_its_start(tmp_path):
    path = write_trace(tmp_path, [(0, "observation", {"scene.rgb": 1}), (0, "chunk", {"actions": 2})])
    lines = path.read_text().splitlines()
    assert len(lines) == 2 and '"t_ns": 0' in lines[0] and '"kind": "chunk"' in lines[1]


def test_a_message_delivered_again_is_kept_once_and_a_changed_one_with_the_same_stamp_twice(tmp_path):
    path = write_trace(tmp_path, [(0, "observation", {"scene.rgb": 1}), (0, "observation", {"scene.rgb": 1}),
                                  (0, "chunk", {"actions": 2}), (0, "chunk", {"actions": 3})])
    assert len(path.read_text().splitlines()) == 3


def test_traces_of_the_same_chain_started_at_other_sim_times_are_identical(tmp_path):
    records = [(0, "observation", {"scene.rgb": 1}), (0, "chunk", {"actions": 2}), (100, "observation", {"x": 3})]
    a = write_trace(tmp_path / "a", records, start_ns=5_000_000_000)
    b = write_trace(tmp_path / "b", records, start_ns=9_100_000_000)
    assert first_divergence(a, b) is None


def test_the_first_differing_record_is_named_with_its_time_and_parts(tmp_path):
    a = write_trace(tmp_path / "a", [(0, "observation", {"scene.rgb": 1, "joint_state": 5}),
                                     (100_000_000, "observation", {"scene.rgb": 2, "joint_state": 6})])
    b = write_trace(tmp_path / "b", [(0, "observation", {"scene.rgb": 1, "joint_state": 5}),
                                     (100_000_000, "observation", {"scene.rgb": 2, "joint_state": 7})])
    assert first_divergence(a, b) == "record 2: the observation at 0.100 s differs in joint_state"


def test_a_record_at_another_time_and_a_shorter_trace_are_named(tmp_path):
    a = write_trace(tmp_path / "a", [(0, "observation", {}), (100, "chunk", {})])
    b = write_trace(tmp_path / "b", [(0, "observation", {}), (200, "chunk", {})])
    c = write_trace(tmp_path / "c", [(0, "observation", {})])
    assert "record 2: chunk at 0.000 s" in first_divergence(a, b)
    assert first_divergence(a, c).startswith("identical for 1 records, then")


def test_directories_without_a_common_chain_are_refused(tmp_path):
    write_trace(tmp_path / "a", [], seed=1)
    write_trace(tmp_path / "b", [], seed=2)
    with pytest.raises(FileNotFoundError, match="no chain traced in both"):
        compare_trace_dirs(tmp_path / "a", tmp_path / "b")


def test_the_trace_diff_tool_exits_1_when_a_chain_differs_and_0_when_none_does(tmp_path):
    write_trace(tmp_path / "a", [(0, "chunk", {"actions": 1})])
    write_trace(tmp_path / "b", [(0, "chunk", {"actions": 2})])
    write_trace(tmp_path / "c", [(0, "chunk", {"actions": 1})])
    differ = subprocess.run([sys.executable, str(TOOL), str(tmp_path / "a"), str(tmp_path / "b")],
                            capture_output=True, text=True, timeout=60)
    assert differ.returncode == 1 and "seed_7.jsonl: record 1: the chunk at 0.000 s differs in actions" in differ.stdout
    same = subprocess.run([sys.executable, str(TOOL), str(tmp_path / "a"), str(tmp_path / "c")],
                          capture_output=True, text=True, timeout=60)
    assert same.returncode == 0 and "seed_7.jsonl: identical" in same.stdout
