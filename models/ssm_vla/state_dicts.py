"""Comparing a state dict with a model before loading it: every problem named, not just the first."""

from __future__ import annotations

from collections.abc import Mapping


def state_dict_problems(own: Mapping, state: Mapping) -> list[str]:
    """Missing, unexpected and mis-shaped keys of `state` against a model's own state dict (empty: fits)."""
    missing = sorted(set(own) - set(state))
    unexpected = sorted(set(state) - set(own))
    shapes = [f"{k}: file {tuple(state[k].shape)} vs model {tuple(own[k].shape)}"
              for k in sorted(set(own) & set(state)) if tuple(state[k].shape) != tuple(own[k].shape)]
    problems = []
    if missing:
        problems.append(f"missing keys ({len(missing)}): {', '.join(missing)}")
    if unexpected:
        problems.append(f"unexpected keys ({len(unexpected)}): {', '.join(unexpected)}")
    if shapes:
        problems.append(f"shape mismatches ({len(shapes)}), the file is for another config: {'; '.join(shapes)}")
    return problems


def load_checked(model, state: Mapping, mismatches: list[str], error: type[Exception], where: str) -> None:
    """Load `state` into `model` strictly, after refusing (one `error` naming all of them) config `mismatches`
    ('field: checkpoint X, requested Y') and missing, unexpected or mis-shaped keys."""
    if mismatches:
        raise error(f"{where}: the checkpoint's config does not match the requested model: " + "; ".join(mismatches))
    problems = state_dict_problems(model.state_dict(), state)
    if problems:
        raise error(f"{where}: state dict does not fit the model: " + "; ".join(problems))
    model.load_state_dict(dict(state), strict=True)
