"""Closed-loop evaluation: CALVIN scoring, chain planning, the report, and the harness on the scripted expert."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest
from cli_helpers import single_json_object, ssm_vla
from PIL import Image
from ssm_vla_policy.eval_report import (RolloutFrame, write_html, write_rollout_gif, write_rollout_strip,
                                        write_task_bars)
from ssm_vla_policy.eval_results import ChainResult, SubtaskResult, average_length, per_task, success_after, summary
from ssm_vla_policy.evaluation import plan_chains
from ssm_vla.provenance import code_revision
from ssm_vla.robot.description import HOME_ARM_POSITIONS
from ssm_vla.robot.kinematics import PiperKinematics
from ssm_vla_policy.execution.safety import WorkspaceBox
from ssm_vla_policy.inference.schedule import NewestSlot, ReplanSchedule
from ssm_vla_policy.inference.workspace import keep_in_workspace


def chain(seed: int, outcomes: list[bool], tasks=("open_drawer", "put_ball_in_box", "lift_blue_block")):
    subtasks = [SubtaskResult(t, f"do {t}", ok, 5.0 if ok else 20.0) for t, ok in zip(tasks, outcomes)]
    return ChainResult(seed, tuple(tasks), subtasks)


def test_a_chain_counts_the_subtasks_done_in_a_row_from_the_start():
    assert chain(0, [True, True, False]).completed == 2
    assert chain(0, [False]).completed == 0
    assert chain(0, [True, True, True]).completed == 3


def test_success_after_k_and_average_length_follow_calvin():
    chains = [chain(0, [True, True, True]), chain(1, [True, False]), chain(2, [False]), chain(3, [True, True, False])]
    assert success_after(chains, 3) == [0.75, 0.5, 0.25]
    assert average_length(chains) == pytest.approx((3 + 1 + 0 + 2) / 4)


def test_per_task_counts_every_attempted_subtask_once():
    chains = [chain(0, [True, True, False]), chain(1, [False])]
    figures = per_task(chains)
    assert figures["open_drawer"] == {"episodes": 2, "successes": 1, "success": 0.5, "mean_sim_s_to_success": 5.0}
    assert figures["lift_blue_block"]["episodes"] == 1 and figures["lift_blue_block"]["successes"] == 0
    assert summary(chains, 3)["success_after"] == [0.5, 0.5, 0.0]


def test_single_task_plans_give_each_task_the_same_number_of_episodes_with_fresh_seeds():
    chains = plan_chains(3, 1, "A", 500, tasks=["open_drawer", "put_ball_in_box"])
    assert [c.tasks for c in chains] == [("open_drawer",), ("put_ball_in_box",)] * 3
    assert [c.seed for c in chains] == list(range(500, 506))


def test_chains_are_valid_five_task_chains_and_the_same_for_the_same_seed():
    first, again = plan_chains(4, 5, "D", 7), plan_chains(4, 5, "D", 7)
    assert first == again
    assert all(len(c.tasks) == 5 and len(set(c.tasks)) == 5 for c in first)
    assert len({c.tasks for c in first}) > 1


def test_an_instructions_file_replaces_the_phrasing_of_the_tasks_it_names():
    chains = plan_chains(2, 1, "A", 0, tasks=["open_drawer", "lift_blue_block"],
                         instructions={"open_drawer": ["pull the drawer out"]})
    said = {c.tasks[0]: c.instructions[0] for c in chains}
    assert said["open_drawer"] == "pull the drawer out" and said["lift_blue_block"] != "pull the drawer out"


@pytest.mark.parametrize("kwargs, message", [
    ({"tasks": ["fly_away"]}, "unknown task"),
    ({"tasks": ["open_drawer"], "chain_length": 5}, "use it with --chain-length 1"),
    ({"instructions": {"fly_away": ["go"]}}, "instructions for unknown task"),
])
def test_a_plan_that_cannot_run_is_refused_naming_why(kwargs, message):
    args = {"count": 1, "chain_length": 1, "variant": "A", "seed": 0, **kwargs}
    with pytest.raises(ValueError, match=message):
        plan_chains(**args)


def test_an_unknown_aggregation_is_refused_in_one_line_before_any_graph_starts():
    done = ssm_vla("eval", "--aggregation", "average", "--chains", "1", timeout=60)
    assert done.returncode == 2 and "--aggregation must be one of replace, temporal_ensemble, first_k" in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1, done.stderr


def test_an_unknown_tool_orientation_is_refused_in_one_line_before_any_graph_starts():
    done = ssm_vla("eval", "--tool-orientation", "level", "--chains", "1", timeout=60)
    assert done.returncode == 2 and "--tool-orientation must be one of free, top_down" in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1, done.stderr


def test_the_replan_schedule_answers_the_first_observation_then_every_nth():
    schedule = ReplanSchedule(3)
    assert [schedule.due() for _ in range(7)] == [True, False, False, True, False, False, True]
    schedule.reset()
    assert schedule.due()


def test_the_newest_observation_replaces_one_still_waiting_for_the_worker():
    slot: NewestSlot[int] = NewestSlot()
    assert slot.put(1) is None
    assert slot.put(2) == 1  # 1 was never started: dropped
    assert slot.take(0.1) == 2 and slot.take(0.01) is None


def test_a_chunk_that_dips_below_the_workspace_floor_is_moved_just_inside_it_and_the_rest_kept():
    kinematics = PiperKinematics()
    start = kinematics.forward(np.asarray(HOME_ARM_POSITIONS))[:3, 3]
    box = WorkspaceBox()
    rows = np.zeros((10, 7))
    rows[:, 2] = (box.z_min - 0.01 - start[2]) / 5  # down to 1 cm below the floor by row 5, then 1 cm further
    rows[:, 0], rows[:, 6] = 0.002, 0.03
    out, moved = keep_in_workspace(rows, "ee_delta@1", np.asarray(HOME_ARM_POSITIONS), kinematics, box)
    path = start + np.cumsum(out[:, :3], axis=0)
    assert moved == 6 and np.all(path[:, 2] >= box.z_min) and path[-1, 2] == pytest.approx(box.z_min + 0.001)
    assert np.allclose(path[:4], start + np.cumsum(rows[:4, :3], axis=0))  # rows above the floor unchanged
    assert np.allclose(out[:, [0, 1, 3, 4, 5, 6]], rows[:, [0, 1, 3, 4, 5, 6]])  # x, rotation, gripper as asked
    same, none = keep_in_workspace(rows, "joint_absolute@1", np.asarray(HOME_ARM_POSITIONS), kinematics, box)
    assert none == 0 and np.array_equal(same, rows)


def test_a_rollout_strip_shows_moments_evenly_spaced_in_sim_time_even_when_a_frame_is_missing(tmp_path):
    kept = [i for i in range(61) if i != 5]  # 10 Hz for 6 s, one observation missed at 0.5 s
    frames = [RolloutFrame(0.1 * i, np.full((32, 32, 3), i, np.uint8), None, None) for i in kept]
    strip = np.asarray(Image.open(write_rollout_strip(frames, "open the drawer", True, tmp_path / "strip.png")))
    panel_h, panel_w = strip.shape[0] // 2, strip.shape[1] // 3
    shown = [int(strip[row * panel_h + 40, col * panel_w + 5, 0]) for row in range(2) for col in range(3)]
    assert shown == [0, 12, 24, 36, 48, 60]  # 0.0, 1.2, ... 6.0 s


def test_a_rollout_gif_has_a_frame_per_two_observations_and_the_report_links_every_gif(tmp_path):
    frames = [RolloutFrame(0.1 * i, np.full((32, 32, 3), i, np.uint8), np.zeros((32, 32, 3), np.uint8),
                           (1, 2, 3, 4, 5, 6, 7, 8)) for i in range(10)]
    gif = write_rollout_gif(frames, "open the drawer", False, tmp_path / "rollouts" / "a.gif")
    assert Image.open(gif).n_frames == 5
    report = {"per_task": {"open_drawer": {"episodes": 2, "successes": 1, "success": 0.5,
                                           "mean_sim_s_to_success": 4.0}},
              "success_after": [0.5], "avg_len": 0.5, "chains": 2, "chain_length": 1, "variant": "A", "seed": 0,
              "planned": 2, "policy": "model", "checkpoint": "ckpt", "timing": "lockstep"}
    bars = write_task_bars(report["per_task"], tmp_path / "bars.png", "test")
    page = write_html(report, bars, [{"gif": "rollouts/a.gif", "task": "open_drawer", "seed": 0, "success": False,
                                      "sim_s": 20.0, "instruction": "open the drawer"}], tmp_path / "index.html")
    text = page.read_text()
    assert "rollouts/a.gif" in text and "bars.png" in text and "1/2" in text


@pytest.mark.ros
def test_the_harness_scores_the_scripted_experts_chains_resumes_and_runs_graphs_side_by_side(tmp_path):
    out = tmp_path / "eval"
    args = ["eval", "--policy", "expert", "--chain-length", "2", "--variant", "A", "--seed", "3", "--out", str(out),
            "--json"]
    first = ssm_vla(*args, "--chains", "1", timeout=600)
    assert first.returncode == 0, first.stderr[-2000:]
    done = ssm_vla(*args, "--chains", "2", timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    report = single_json_object(done.stdout)
    assert report["resumed_chains"] == 1 and report["chains"] == 2
    # the latency covers both runs' chunks, and a rerun with nothing left to do keeps it
    assert report["chunks"] > single_json_object(first.stdout)["chunks"] > 0
    # each run's graph on a ROS domain of its own, not this process's: two evaluations side by side never meet
    own = int(os.environ["ROS_DOMAIN_ID"])
    assert len(report["ros_domains"]) == 1 and report["ros_domains"][0] != own
    again = single_json_object(ssm_vla(*args, "--chains", "2", timeout=600).stdout)
    assert again["resumed_chains"] == 2 and again["chunks"] == report["chunks"]
    assert again["ros_domains"] == [] and again["logs"] == ""  # nothing left to run: no graph started
    assert again["latency_p99_ms"] == report["latency_p99_ms"]
    chains = report["chain_results"]
    assert report["avg_len"] == pytest.approx(np.mean([c["completed"] for c in chains]))
    assert report["success_after"] == [np.mean([c["completed"] >= k for c in chains]) for k in (1, 2)]
    assert sum(t["episodes"] for t in report["per_task"].values()) == sum(len(c["subtasks"]) for c in chains)
    assert report["avg_len"] >= 1.0  # the expert solves its tasks
    for c in chains:  # a chain stops at its first failure
        outcomes = [s["success"] for s in c["subtasks"]]
        assert outcomes == [True] * c["completed"] + ([False] if c["completed"] < 2 else [])
    lines = (out / "chains.jsonl").read_text().splitlines()
    assert [json.loads(line)["seed"] for line in lines] == [3, 4]
    # every chain names the code that ran it, and the result every revision among them
    assert {json.loads(line)["code"] for line in lines} == {code_revision()}
    assert report["code_revisions"] == [code_revision()]
    # Lock-step repeats exactly, so two graphs side by side give the same chains as one graph did (sim times too).
    parallel = ssm_vla(*args[:-3], "--out", str(tmp_path / "parallel"), "--json", "--chains", "2", "--workers", "2",
                       timeout=600)
    assert parallel.returncode == 0, parallel.stderr[-2000:]
    side_by_side = single_json_object(parallel.stdout)
    assert [c["subtasks"] for c in side_by_side["chain_results"]] == [c["subtasks"] for c in chains]
    assert len(set(side_by_side["ros_domains"]) - {own}) == 2


def test_an_episode_of_the_model_policy_repeats_exactly_on_a_busier_machine(tmp_path):
    # Lock-step must make the outcome independent of the machine's load: the bundled policy's episode, once
    # as it is and once beside a process that keeps a core busy, succeeds or fails at the same sim tick.
    import subprocess
    import sys

    from ssm_vla_policy.eval_trace import compare_trace_dirs

    args = ["eval", "--variant", "A", "--tasks", "put_ball_in_box", "--chain-length", "1", "--chains", "1",
            "--seed", "100000", "--time-limit", "12", "--json"]
    quiet = ssm_vla(*args, "--out", str(tmp_path / "quiet"), "--trace", str(tmp_path / "trace-quiet"), timeout=600)
    assert quiet.returncode == 0, quiet.stderr[-2000:]
    hog = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        busy = ssm_vla(*args, "--out", str(tmp_path / "busy"), "--trace", str(tmp_path / "trace-busy"), timeout=600)
    finally:
        hog.kill()
        hog.wait()
    assert busy.returncode == 0, busy.stderr[-2000:]
    subtasks = [single_json_object(r.stdout)["chain_results"][0]["subtasks"] for r in (quiet, busy)]
    kinds = {line.split('"kind": "')[1].split('"')[0]
             for line in (tmp_path / "trace-quiet" / "seed_100000.jsonl").read_text().splitlines()}
    assert kinds == {"observation", "chunk"}
    divergence = compare_trace_dirs(tmp_path / "trace-quiet", tmp_path / "trace-busy")
    assert subtasks[0] == subtasks[1], divergence
    assert divergence == {"seed_100000.jsonl": None}  # every observation and chunk the same, not only the outcome


def _processes_naming(text: str) -> list[int]:
    """PIDs whose command line mentions `text` (the graph's nodes name their run directory's params file)."""
    from pathlib import Path

    found = []
    for cmdline in Path("/proc").glob("[0-9]*/cmdline"):
        try:
            if text in cmdline.read_bytes().decode(errors="replace"):
                found.append(int(cmdline.parent.name))
        except OSError:  # the process ended while we looked
            continue
    return found


def test_sigint_stops_an_evaluation_with_graphs_side_by_side_and_keeps_the_finished_chains(tmp_path):
    import signal
    import subprocess
    import time

    from conftest import VENV_BIN

    out = tmp_path / "eval"
    run = subprocess.Popen([str(VENV_BIN / "ssm-vla"), "eval", "--policy", "expert", "--variant", "A", "--tasks",
                            "close_drawer", "--chain-length", "1", "--chains", "8", "--workers", "2", "--out",
                            str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 300
        while not (out / "chains.jsonl").is_file() or not (out / "chains.jsonl").read_text().strip():
            assert run.poll() is None and time.monotonic() < deadline, "no chain finished"
            time.sleep(0.5)
        run.send_signal(signal.SIGINT)
        stdout, _ = run.communicate(timeout=60)
    finally:
        if run.poll() is None:
            run.kill()
            run.wait()
    assert run.returncode != 0
    assert "stopped early: interrupted" in stdout
    kept = (out / "chains.jsonl").read_text().splitlines()
    assert 1 <= len(kept) < 8
    assert _processes_naming(str(out)) == []  # both graphs' nodes are gone


def test_a_stalled_subtask_fails_and_is_counted_apart_from_the_time_limit():
    stalled = ChainResult(1, ("open_drawer",), [SubtaskResult("open_drawer", "open it", False, 3.2, stalled=True)])
    report = summary([stalled, chain(2, [False])], chain_length=1)
    assert report["stalled_subtasks"] == 1 and report["avg_len"] == 0.0


def _expert_chains_with_a_fault(tmp_path, ros_node, inject, limits, on_subtask=lambda *_: None):
    """Two put_ball_in_box chains of the scripted expert through the lock-step graph; `inject(ros_node, spin)` runs
    on a thread of its own once the first chain is 1 s of sim time in (`spin(future)` waits for a call of its own).
    Returns the GraphRun; what `inject` raised is asserted absent."""
    import threading

    from rclpy.executors import SingleThreadedExecutor
    from ssm_vla.interface import STACK
    from ssm_vla_msgs.msg import EpisodeStatus
    from ssm_vla_policy.evaluation import run_chains_on_graph
    from ssm_vla_policy.graph import GraphOptions, build_graph
    from ssm_vla_ros import qos

    graph = build_graph(GraphOptions(profile="sim", timing_mode="lockstep", expert_policy=True,
                                     instruction_from_episode=True, robot_model=False))
    chains = plan_chains(2, 1, "A", 7, ["put_ball_in_box"])
    spinner = SingleThreadedExecutor(context=ros_node.context)
    spinner.add_node(ros_node)
    # Sim time of the first chain's own episode: the bridge's start-up episode (seed 0) must not count, or on a slow
    # machine the fault lands before the first chain has begun.
    elapsed, failures = [0.0], []
    first_seed = chains[0].seed
    ros_node.create_subscription(
        EpisodeStatus, STACK.episode_status,
        lambda m: elapsed.__setitem__(0, float(m.elapsed_s) if m.seed == first_seed else 0.0), qos.STATUS)

    def spin(future) -> None:
        spinner.spin_until_future_complete(future, timeout_sec=20.0)
        assert future.result() is not None, "no answer"

    def injector() -> None:
        try:
            while elapsed[0] < 1.0:
                spinner.spin_once(timeout_sec=0.05)
            inject(ros_node, spin)
        except (AssertionError, RuntimeError) as exc:  # reported by the assertion below
            failures.append(repr(exc))

    thread = threading.Thread(target=injector, daemon=True)
    thread.start()
    run = run_chains_on_graph(graph, chains, tmp_path / "run", limits=limits, policy=False, on_subtask=on_subtask)
    thread.join(30.0)
    spinner.shutdown()
    assert failures == [] and run.error is None, (failures, run.error)
    return run


@pytest.mark.ros
def test_a_graph_that_stops_answering_fails_the_subtask_as_stalled_and_the_next_chain_runs(tmp_path, ros_node):
    # The bridge stops publishing joint states mid-episode: the executor then sends nothing, and lock-step sim time
    # cannot move on. The harness must not wait out its wall limit: the subtask fails as stalled, the fault is
    # cleared, and the next chain's reset gets the graph going again.
    import threading

    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter
    from ssm_vla_policy.evaluation import EvalLimits

    stalled = threading.Event()

    def drop_joint_states_until_stalled(node, spin) -> None:
        setter = node.create_client(SetParameters, "/piper_sim_bridge/set_parameters")
        assert setter.wait_for_service(timeout_sec=20.0)  # a request sent before the match is lost
        for value in ("drop", ""):
            future = setter.call_async(SetParameters.Request(
                parameters=[Parameter("fault_joint_states", value=value).to_parameter_msg()]))
            spin(future)
            assert future.result().results[0].successful
            if value:
                stalled.wait(120.0)

    run = _expert_chains_with_a_fault(tmp_path, ros_node, drop_joint_states_until_stalled,
                                      EvalLimits(sim_s_per_subtask=20.0, stall_wall_s=5.0),
                                      on_subtask=lambda _, sub, __: sub.stalled and stalled.set())
    first, second = run.chains
    assert first.subtasks[0].stalled and not first.subtasks[0].success
    assert second.subtasks[0].success and not second.subtasks[0].stalled


@pytest.mark.ros
def test_an_estop_latched_in_one_chain_ends_it_is_released_and_the_next_chain_runs(tmp_path, ros_node):
    # Latched, the executor's e-stop froze the arm for every later chain of a run (a tuning run lost the last 6 of
    # its 20 episodes to one). The harness releases it between chains and names it on the subtask it ended.
    from ssm_vla.interface import STACK
    from ssm_vla_policy.evaluation import EvalLimits
    from std_srvs.srv import Trigger

    def latch_the_estop(node, spin) -> None:
        client = node.create_client(Trigger, STACK.estop_service)
        assert client.wait_for_service(timeout_sec=20.0)  # a request sent before the match is lost
        future = client.call_async(Trigger.Request())
        spin(future)
        assert future.result().success

    run = _expert_chains_with_a_fault(tmp_path, ros_node, latch_the_estop, EvalLimits(sim_s_per_subtask=10.0))
    first, second = run.chains
    assert not first.subtasks[0].success and first.subtasks[0].estop == "e-stop service called"
    assert second.subtasks[0].success and second.subtasks[0].estop == ""
    assert summary(run.chains, chain_length=1)["estopped_subtasks"] == 1
