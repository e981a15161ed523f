"""Broken episode bags, swept: byte flips at seeded offsets, truncations at every record boundary and at a
regular sweep of offsets, missing and corrupt metadata.yaml / episode.json; each fed to the dataset build.

The judgement of one case (the build of a dataset from the one broken bag):
    accepted    a dataset came out, its arrays finite and shaped as the index says, and a bag that needed
                recovery is marked so in the index (bag_state)
    refused     DatasetError (no usable episode) whose text names the bag and the cause, and nothing is left
                in the output directory
    unnamed     refused, without naming the bag
    bad_output  a dataset with non-finite or mis-shaped arrays, or a recovered bag not marked; or a refusal
                that left files behind
    crashed     any other exception
    slow        the build ran past its budget (interrupted)

ROS-free: ssm_vla.data only (the writer of the small valid episode needs the ssm_vla_msgs definitions).
"""

from __future__ import annotations

import json
import random
import shutil
import struct
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ssm_vla_policy.faults.fuzz_messages import _CaseTimeout, _time_limit

MAGIC = b"\x89MCAP0\r\n"


@dataclass(frozen=True)
class BagCase:
    kind: str  # corruption class: "flip8", "truncate", "metadata.yaml:garbage", ...
    detail: str  # which offset / how
    apply: Callable[[Path], None]


@dataclass
class BagVerdict:
    case: BagCase
    outcome: str
    text: str
    seconds: float = 0.0


def _mcap(bag: Path) -> Path:
    return next(bag.glob("*.mcap"))


def record_boundaries(mcap: bytes) -> list[tuple[int, int]]:
    """(offset, opcode) of every top-level mcap record (header, chunks, indexes, summary, footer)."""
    out, offset = [], len(MAGIC)
    while offset + 9 <= len(mcap) - len(MAGIC):
        opcode = mcap[offset]
        (length,) = struct.unpack_from("<Q", mcap, offset + 1)
        out.append((offset, opcode))
        offset += 9 + length
    out.append((offset, -1))  # the closing magic
    return out


def _flip(count: int, seed: int) -> Callable[[Path], None]:
    def apply(bag: Path) -> None:
        path = _mcap(bag)
        data = bytearray(path.read_bytes())
        rng = random.Random(seed)
        for offset in rng.sample(range(len(data)), min(count, len(data))):
            data[offset] ^= rng.randrange(1, 256)
        path.write_bytes(bytes(data))
    return apply


def _truncate(offset: int) -> Callable[[Path], None]:
    def apply(bag: Path) -> None:
        path = _mcap(bag)
        path.write_bytes(path.read_bytes()[:offset])
    return apply


def _rewrite(name: str, make: Callable[[str], str | None]) -> Callable[[Path], None]:
    """Replace a sidecar file's text with make(text); None deletes it."""
    def apply(bag: Path) -> None:
        path = bag / name
        text = path.read_text(encoding="utf-8") if path.exists() else ""
        new = make(text)
        if new is None:
            path.unlink(missing_ok=True)
        else:
            path.write_text(new, encoding="utf-8")
    return apply


def _both(*steps: Callable[[Path], None]) -> Callable[[Path], None]:
    def apply(bag: Path) -> None:
        for step in steps:
            step(bag)
    return apply


def _edit_json(change: Callable[[dict], None]) -> Callable[[str], str]:
    def make(text: str) -> str:
        data = json.loads(text)
        change(data)
        return json.dumps(data)
    return make


def _set(data: dict, path: str, value) -> None:
    *parents, last = path.split(".")
    for part in parents:
        data = data[part]
    data[last] = value


def file_cases() -> list[BagCase]:
    """The sidecar files and the storage file: deleted, emptied, garbage, cut in half, wrong structure."""
    yaml_cases = {
        "deleted": lambda t: None, "empty": lambda t: "", "garbage": lambda t: "{{{: [ not yaml\x00",
        "half": lambda t: t[: len(t) // 2], "a_list": lambda t: "- 1\n- 2\n",
        "no_bagfile_information": lambda t: "something_else: {}\n",
        "custom_data_garbage": lambda t: t.replace('"schema_version": 1', '"schema_version": 1, {'),
        "custom_data_wrong_schema": lambda t: t.replace('"schema_version": 1', '"schema_version": 99'),
        "storage_sqlite": lambda t: t.replace("storage_identifier: mcap", "storage_identifier: sqlite3"),
        "no_files": lambda t: t.replace("relative_file_paths:", "relative_file_paths: []\nold_paths:"),
        "counts_negative": lambda t: t.replace("message_count: ", "message_count: -"),
        "binary": lambda t: "\x00\xff\xfe" * 50,
    }
    json_cases = {
        "deleted": lambda t: None, "empty": lambda t: "", "garbage": lambda t: "{not json",
        "half": lambda t: t[: len(t) // 2], "a_list": lambda t: "[1, 2]", "null": lambda t: "null",
        "wrong_schema": _edit_json(lambda d: _set(d, "sidecar_schema", 99)),
        "metadata_missing": _edit_json(lambda d: d.pop("metadata")),
        "metadata_a_string": _edit_json(lambda d: _set(d, "metadata", "x")),
        "tasks_empty": _edit_json(lambda d: _set(d, "metadata.tasks", [])),
        "storage_a_list": _edit_json(lambda d: _set(d, "storage", [])),
        "storage_file_elsewhere": _edit_json(lambda d: _set(d, "storage.file", "../../etc/passwd")),
        "flushed_a_number": _edit_json(lambda d: _set(d, "flushed", 7)),
        "flushed_topics_a_list": _edit_json(lambda d: _set(d, "flushed.topics", [1])),
        "flushed_counts_strings": _edit_json(lambda d: _set(d, "flushed.topics", {"/observation": "many"})),
        "flush_period_a_string": _edit_json(lambda d: _set(d, "storage.flush_period_s", "soon")),
    }
    cases = [BagCase(f"metadata.yaml:{k}", k, _rewrite("metadata.yaml", f)) for k, f in yaml_cases.items()]
    for k, f in json_cases.items():
        cases.append(BagCase(f"episode.json:{k}", k, _rewrite("episode.json", f)))
        # Without metadata.yaml the sidecar is all a reader has: the interrupted-recording path.
        cases.append(BagCase(f"episode.json:{k}+no_metadata.yaml", k,
                             _both(_rewrite("metadata.yaml", lambda t: None), _rewrite("episode.json", f))))
    cases += [BagCase("mcap:deleted", "deleted", lambda b: _mcap(b).unlink()),
              BagCase("mcap:empty", "empty", lambda b: _mcap(b).write_bytes(b"")),
              BagCase("mcap:magic_only", "magic only", lambda b: _mcap(b).write_bytes(MAGIC)),
              BagCase("mcap:garbage", "random bytes", lambda b: _mcap(b).write_bytes(random.Random(1).randbytes(4096)))]
    return cases


def bag_cases(valid: Path, seed: int = 0, flips: int = 10, truncations: int = 40) -> list[BagCase]:
    """Every case for one valid bag: flips of 1, 8 and 64 bytes (`flips` seeds each), truncations at the
    boundaries of every kind of top-level record (and one byte either side) plus `truncations` evenly spaced
    offsets, with and without metadata.yaml (a finished bag vs an interrupted recording), and the file cases."""
    data = _mcap(valid).read_bytes()
    cases: list[BagCase] = []
    for count in (1, 8, 64):
        for i in range(flips):
            s = seed * 1_000_003 + count * 1009 + i
            cases.append(BagCase(f"flip{count}", f"seed {s}", _flip(count, s)))
    # Each kind of record's first and last (header, schema, channel, chunk, message index, data end, summary
    # records, footer): one byte short of it, at it, one byte into it.
    by_opcode: dict[int, list[int]] = {}
    for offset, opcode in record_boundaries(data):
        by_opcode.setdefault(opcode, []).append(offset)
    starts = {o for offsets in by_opcode.values() for o in (offsets[0], offsets[-1])} | {4, len(MAGIC)}
    boundaries = sorted({o + d for o in starts for d in (-1, 0, 1) if 0 < o + d < len(data)})
    spaced = sorted({round(len(data) * (i + 1) / (truncations + 1)) for i in range(truncations)})
    for kind, offsets in (("truncate_at_record", boundaries), ("truncate_swept", spaced)):
        for offset in offsets:
            cases.append(BagCase(kind, f"at byte {offset} of {len(data)}", _truncate(offset)))
            cases.append(BagCase(f"{kind}+no_metadata.yaml", f"at byte {offset} of {len(data)}",
                                 _both(_truncate(offset), _rewrite("metadata.yaml", lambda t: None))))
    return cases + file_cases()


def _dataset_problem(out: Path, bag_state_expected: str | None) -> str | None:
    """Why the dataset at out is not well-formed (None: it is)."""
    from ssm_vla.data.dataset import Dataset

    dataset = Dataset(out)
    for index, entry in enumerate(dataset.episodes):
        arrays = dataset.load(index)
        length = entry["length"]
        for name, array in arrays.items():
            if array.shape[0] != length:
                return f"{name} has {array.shape[0]} rows, the index says {length}"
            if array.dtype.kind == "f" and not np.all(np.isfinite(array)):
                return f"{name} holds NaN/Inf"
        if bag_state_expected and entry["bag_state"] != bag_state_expected:
            return f"the bag was {bag_state_expected} but the index says {entry['bag_state']!r}"
    for stats in dataset.index["stats"].values():
        if not all(np.all(np.isfinite(v)) for v in stats.values()):
            return "statistics hold NaN/Inf"
    return None


def judge_bag(valid: Path, case: BagCase, work: Path, budget_s: float = 30.0) -> BagVerdict:
    """Copy the valid bag, break it, build a dataset from it, and judge what happened."""
    from ssm_vla.data.bags import open_episode
    from ssm_vla.data.dataset import DatasetError, build_dataset

    bag = work / valid.name
    out = work / "dataset"
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir(parents=True)
    shutil.copytree(valid, bag)
    case.apply(bag)
    started = time.perf_counter()
    try:
        with _time_limit(budget_s):
            report = build_dataset([bag], out, progress=False)
    except _CaseTimeout:
        return BagVerdict(case, "slow", f"the build ran past {budget_s:g} s", budget_s)
    except DatasetError as exc:
        took = time.perf_counter() - started
        text = str(exc)
        left = sorted(str(p.relative_to(work)) for p in out.rglob("*")) if out.exists() else []
        if left or out.exists():
            return BagVerdict(case, "bad_output", f"refused but left {left or [out.name]} behind: {text}", took)
        if str(bag) not in text:
            return BagVerdict(case, "unnamed", text, took)
        cause = text.split(str(bag), 1)[1].lstrip(": ")
        return BagVerdict(case, "refused" if len(cause) > 3 else "unnamed", text, took)
    except Exception as exc:  # noqa: BLE001 -- what the sweep is looking for
        return BagVerdict(case, "crashed", f"{type(exc).__name__}: {exc}"[:500], time.perf_counter() - started)
    took = time.perf_counter() - started
    try:
        state = open_episode(bag).state
        problem = _dataset_problem(out, state if state != "complete" else None)
    except Exception as exc:  # noqa: BLE001 -- a dataset the build made but that cannot be read back is bad output
        problem = f"the dataset cannot be read back: {type(exc).__name__}: {exc}"
    if problem:
        return BagVerdict(case, "bad_output", problem, took)
    if took > budget_s:
        return BagVerdict(case, "slow", f"accepted after {took:.1f} s", took)
    return BagVerdict(case, "accepted", f"{report.episodes} episode(s), {report.frames} frames, bag {state}", took)


def sweep_bags(valid: Path, work: Path, cases: Iterable[BagCase], budget_s: float = 30.0,
               progress: Callable[[str], None] | None = None) -> list[BagVerdict]:
    verdicts = []
    cases = list(cases)
    for i, case in enumerate(cases):
        verdicts.append(judge_bag(valid, case, work / "case", budget_s))
        if progress and (i + 1) % 50 == 0:
            progress(f"bags: {i + 1}/{len(cases)} cases")
    shutil.rmtree(work / "case", ignore_errors=True)
    return verdicts


def bag_table(verdicts: Iterable[BagVerdict]) -> dict[str, dict]:
    out: dict[str, dict] = {}
    for v in verdicts:
        row = out.setdefault(v.case.kind, {"example": "", "defect": ""})
        row[v.outcome] = row.get(v.outcome, 0) + 1
        if v.outcome == "refused" and not row["example"]:
            row["example"] = v.text.split("nothing written: ", 1)[-1]  # the bag's refusal, not the dataset's
        if v.outcome in ("unnamed", "bad_output", "crashed", "slow") and not row["defect"]:
            row["defect"] = f"{v.case.detail}: {v.outcome}: {v.text}"
    return out


# ------------------------------------------------------------------------------------ a small valid bag

def write_small_episode(path: Path, steps: int = 12, period_s: float = 0.1, size: int = 8) -> Path:
    """A short valid episode bag as the recorder writes one: observations of two cameras, joint commands with
    the gripper, episode status. Enough for `dataset build` to make an episode of `steps` frames."""
    from ament_index_python.packages import get_package_share_directory
    from ssm_vla.data.bags import EpisodeBagWriter, load_typestore
    from ssm_vla.data.episode_metadata import EpisodeMetadata
    from ssm_vla.interface import DRIVER, DRIVER_JOINT_NAMES, STACK
    from ssm_vla.robot.description import HOME_ARM_POSITIONS

    from ssm_vla_policy.ament import ensure_ament_prefix_path

    ensure_ament_prefix_path()
    store = load_typestore([Path(get_package_share_directory("ssm_vla_msgs")) / "msg"])
    t = store.types
    meta = EpisodeMetadata(tasks=["lift_blue_block"], instructions=["lift the blue block"], source="fuzz", seed=0,
                           variant="A", action_space="ee_delta@1", control_period_s=period_s)
    writer = EpisodeBagWriter(path, meta, store)
    kinds = {STACK.observation: "ssm_vla_msgs/msg/Observation", DRIVER.joint_command: "sensor_msgs/msg/JointState",
             STACK.episode_status: "ssm_vla_msgs/msg/EpisodeStatus"}
    for topic, msgtype in kinds.items():
        writer.add_topic("/" + topic, msgtype)

    def header(s: float, frame: str = ""):
        ns = round(s * 1e9)
        return t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9),
                                        frame_id=frame)

    def joints(s: float, q):
        return t["sensor_msgs/msg/JointState"](header=header(s), name=list(DRIVER_JOINT_NAMES),
                                               position=np.asarray(q, dtype=np.float64), velocity=np.zeros(0),
                                               effort=np.zeros(0))

    def image(s: float, encoding: str, pixels: np.ndarray):
        data = np.ascontiguousarray(pixels).view(np.uint8).ravel()
        return t["sensor_msgs/msg/Image"](header=header(s), height=size, width=size, encoding=encoding,
                                          is_bigendian=0, step=data.size // size, data=data)

    def put(topic: str, s: float, msg) -> None:
        writer.write("/" + topic, round(s * 1e9), store.serialize_cdr(msg, kinds[topic]))

    start = 100.0
    for k in range(steps):
        s = start + k * period_s
        arm = np.asarray(HOME_ARM_POSITIONS) + 0.01 * np.sin(0.5 * k + np.arange(6))
        put(STACK.episode_status, s, t["ssm_vla_msgs/msg/EpisodeStatus"](
            header=header(s), episode_id=1, seed=0, variant="A", tasks=["lift_blue_block"],
            subtask_done=np.array([False]), current_subtask=0, instruction="lift the blue block", success=False,
            elapsed_s=k * period_s))
        put(DRIVER.joint_command, s, joints(s, [*arm, 0.03]))
        frames = []
        for c, camera in enumerate(("scene", "wrist")):
            roi = t["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
            info = t["sensor_msgs/msg/CameraInfo"](
                header=header(s), height=size, width=size, distortion_model="plumb_bob", d=np.zeros(5),
                k=np.array([10.0, 0, size / 2, 0, 10.0, size / 2, 0, 0, 1]), r=np.eye(3).ravel(), p=np.zeros(12),
                binning_x=0, binning_y=0, roi=roi)
            frames.append(t["ssm_vla_msgs/msg/CameraFrame"](
                name=camera, rgb=image(s, "rgb8", np.full((size, size, 3), 10 * k + c, np.uint8)),
                depth=image(s, "32FC1", np.full((size, size), 0.5, np.float32)), info=info))
        pose = t["geometry_msgs/msg/PoseStamped"](header=header(s), pose=t["geometry_msgs/msg/Pose"](
            position=t["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=0.0),
            orientation=t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)))
        put(STACK.observation, s, t["ssm_vla_msgs/msg/Observation"](
            header=header(s, "base_link"), cameras=frames, joint_state=joints(s, [*arm, 0.03]), ee_pose=pose,
            instruction="lift the blue block", sync_skew_s=0.0))
        writer.flush()  # several chunks: truncations and flips land in different ones
    writer.close(success=False)
    return path
