"""Broken bags, swept: byte flips, truncations at record boundaries and across the file, missing and corrupt
metadata.yaml / episode.json, each fed to `dataset build`; nothing crashes, every refusal names the bag."""

from __future__ import annotations

import json

import pytest
from mcap.records import Schema
from ssm_vla.data.bags import BagError, _typestore_from_schemas, check_episode, open_episode, read_sidecar
from ssm_vla.data.dataset import DatasetError, build_dataset
from ssm_vla_policy.faults import fuzz_bags as fb
from synthetic_bags import Recipe, write_episode

BAD = ("unnamed", "bad_output", "crashed", "slow")


@pytest.fixture(scope="module")
def valid(tmp_path_factory):
    return write_episode(tmp_path_factory.mktemp("fuzz") / "valid_bag", Recipe(steps=6))


@pytest.fixture(scope="module")
def verdicts(valid, tmp_path_factory):
    cases = fb.bag_cases(valid, seed=0, flips=4, truncations=10)
    return fb.sweep_bags(valid, tmp_path_factory.mktemp("work"), cases)


def of(verdicts, prefix):
    found = [v for v in verdicts if v.case.kind.startswith(prefix)]
    assert found, prefix
    return found


def problems(found):
    return [f"{v.case.kind} {v.case.detail}: {v.outcome}: {v.text[:200]}" for v in found if v.outcome in BAD]


def test_the_valid_bag_builds(valid, tmp_path):
    assert build_dataset([valid], tmp_path / "ds", progress=False).episodes == 1


def test_truncations_cover_every_kind_of_record_and_the_whole_file(valid):
    data = fb._mcap(valid).read_bytes()
    opcodes = {op for _, op in fb.record_boundaries(data)}
    assert {0x01, 0x03, 0x04, 0x06, 0x0F, 0x02} <= opcodes  # header, schema, channel, chunk, data end, footer
    offsets = [int(c.detail.split()[2]) for c in fb.bag_cases(valid, truncations=10) if c.kind == "truncate_swept"]
    assert len(offsets) == 10 and offsets[0] < len(data) / 10 and offsets[-1] > 0.9 * len(data)


def test_every_truncation_is_refused_naming_the_bag_or_recovered_and_marked_so(verdicts):
    found = of(verdicts, "truncate")
    assert problems(found) == []
    assert {v.outcome for v in found} == {"accepted", "refused"}  # both happen: cut early refused, late recovered
    assert all("damaged" in v.text or "interrupted" in v.text for v in found if v.outcome == "accepted")


def test_byte_flips_never_crash_the_build_and_what_is_built_is_finite(verdicts):
    assert problems(of(verdicts, "flip")) == []


def test_missing_or_corrupt_sidecar_files_are_refused_naming_the_bag_or_read_without_them(verdicts):
    found = of(verdicts, "metadata.yaml") + of(verdicts, "episode.json") + of(verdicts, "mcap:")
    assert problems(found) == []
    refused = [v for v in found if v.outcome == "refused"]
    assert any("metadata.yaml" in v.text for v in refused) and any("episode.json" in v.text for v in refused)


# --- what the sweep found, fixed ---------------------------------------------------------------------------

def sidecar_edit(bag, change):
    path = bag / "episode.json"
    data = json.loads(path.read_text())
    change(data)
    path.write_text(json.dumps(data))
    (bag / "metadata.yaml").unlink()


@pytest.mark.parametrize(("change", "named"), [
    (lambda d: d.__setitem__("storage", []), "storage is a list"),  # was: AttributeError
    (lambda d: d.__setitem__("flushed", 7), "flushed is a int"),  # was: AttributeError
    (lambda d: d["storage"].__setitem__("file", "../../elsewhere.mcap"), "storage.file"),  # read outside the bag
    (lambda d: d["flushed"].__setitem__("topics", {"/observation": "many"}), "flushed.topics"),
], ids=["storage_list", "flushed_number", "file_outside", "counts_strings"])
def test_a_sidecar_of_the_wrong_shape_is_refused_naming_the_field(valid, tmp_path, change, named):
    import shutil

    bag = shutil.copytree(valid, tmp_path / "bag")
    sidecar_edit(bag, change)
    with pytest.raises(BagError, match=f"episode.json: {named}"):
        read_sidecar(bag)
    with pytest.raises(DatasetError, match=str(bag)):
        build_dataset([bag], tmp_path / "ds", progress=False)
    assert not (tmp_path / "ds").exists()


@pytest.mark.parametrize("keep", [8, 9], ids=["magic_only", "one_byte_more"])
def test_a_file_cut_just_after_its_magic_is_refused_naming_the_bag_not_a_crash(valid, tmp_path, keep):
    import shutil

    bag = shutil.copytree(valid, tmp_path / "bag")
    mcap = fb._mcap(bag)
    mcap.write_bytes(mcap.read_bytes()[:keep])  # was: TypeError from rosbags' reader
    with pytest.raises(BagError, match=f"{bag}: .*unreadable although metadata.yaml says the recording finished"):
        open_episode(bag)


def test_a_schema_that_is_not_utf8_is_refused_naming_the_bag(tmp_path):
    schema = Schema(id=1, name="sensor_msgs/msg/JointState", encoding="ros2msg", data=b"\xaf\xff int32 x")
    with pytest.raises(BagError, match=r"definition of 'sensor_msgs/msg/JointState' is not UTF-8"):
        _typestore_from_schemas(tmp_path, [schema])  # was: UnicodeDecodeError out of the dataset build


def test_a_chunk_size_flipped_to_a_terabyte_is_a_bag_error_not_a_memory_error(valid, tmp_path):
    import shutil
    import struct

    bag = shutil.copytree(valid, tmp_path / "bag")
    mcap = fb._mcap(bag)
    data = bytearray(mcap.read_bytes())
    index = next(o for o, op in fb.record_boundaries(bytes(data)) if op == 0x08)  # the summary's chunk index
    (length,) = struct.unpack_from("<Q", data, index + 1)
    struct.pack_into("<Q", data, index + 9 + length - 16, 2**40)  # its compressed_size: rosbags reads that much
    mcap.write_bytes(bytes(data))
    errors = check_episode(open_episode(bag))  # was: MemoryError out of the dataset build
    assert [str(e) for e in errors] == [f"{bag}: cannot read {mcap.name}: MemoryError: "]


def test_a_command_without_a_finite_gripper_is_refused_naming_the_topic(tmp_path, monkeypatch):
    import synthetic_bags

    monkeypatch.setattr(synthetic_bags, "gripper_command_at", lambda t: float("nan") if t > 0.2 else 0.07)
    bag = write_episode(tmp_path / "bag", Recipe(steps=6))
    with pytest.raises(DatasetError, match=r"joint_ctrl_single: command at .* has no finite gripper"):
        build_dataset([bag], tmp_path / "ds", progress=False)  # was: NaN in the gripper column of the actions
