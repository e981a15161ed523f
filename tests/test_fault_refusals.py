"""What the fault runner keeps of the executor's refusals: its chunks diagnostic holds only the newest one, so the
runner notes each message it sees from the fault on, also while it waits for the last diagnostics after the episode."""

from __future__ import annotations

from types import SimpleNamespace

from ssm_vla_policy.faults.runner import EXECUTOR_CHUNKS, NO_REFUSAL, FaultRun, _note_refusal


def _evaluator(message: str) -> SimpleNamespace:
    return SimpleNamespace(diagnostics={EXECUTOR_CHUNKS: SimpleNamespace(message=message)})


def test_a_refusal_before_the_fault_is_not_counted_as_the_faults():
    run = FaultRun()
    _note_refusal(_evaluator("chunk is 0.600 s old (limit 0.5 s)"), run)
    assert run.rejections == []


def test_each_refusal_from_the_fault_on_is_kept_once_and_the_idle_message_never():
    run = FaultRun(injected_at=1.0)
    for message in (NO_REFUSAL, "ee_delta@1 actions have NaN/Inf in row(s) [0]",
                    "ee_delta@1 actions have NaN/Inf in row(s) [0]", "chunk is 0.600 s old (limit 0.5 s)"):
        _note_refusal(_evaluator(message), run)
    assert run.rejections == ["ee_delta@1 actions have NaN/Inf in row(s) [0]", "chunk is 0.600 s old (limit 0.5 s)"]
