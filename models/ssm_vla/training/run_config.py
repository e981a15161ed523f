"""Run configurations: a preset or a YAML file, the paper's ablations, `--set` overrides and a step count.

Every trainer reads its run the same way. A YAML file is `{preset: NAME, <family>: {...}, train: {...}}`;
`--set <family>.a.b=VALUE` / `--set train.x=VALUE` override single fields (VALUE parsed as YAML); an ablation is a
named mapping of overrides; `--steps S` sets `<family>.optim.total_steps`. The family's own code turns the
result into its typed configs (unknown keys and wrong types raise, naming the key).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from ssm_vla.config import ConfigError
from ssm_vla.training.errors import TrainConfigError


@dataclass
class RunOverrides:
    """What a run asks of its family's preset: the preset's name and nested overrides per section."""

    preset: str
    model: dict[str, Any] = field(default_factory=dict)
    train: dict[str, Any] = field(default_factory=dict)


def merge(base: Mapping[str, Any], overrides: Mapping[str, Any], opaque: Sequence[str] = ("options",)) -> dict[str, Any]:
    """Nested merge of plain mappings; keys in `opaque` (e.g. an encoder's options) are replaced whole."""
    out = dict(base)
    for key, value in overrides.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), dict) and key not in opaque:
            out[key] = merge(out[key], value, opaque)
        else:
            out[key] = value
    return out


def parse_set(item: str, section: str, error: type[ConfigError] = TrainConfigError) -> tuple[list[str], Any]:
    """`SECTION.KEY=VALUE` -> (["SECTION", "KEY", ...], VALUE parsed as YAML)."""
    example = f"{section}.optim.lr=3e-4 or train.val_every=50"
    if "=" not in item:
        raise error(f"--set {item!r}: expected SECTION.KEY=VALUE, e.g. {example}")
    key, raw = item.split("=", 1)
    parts = key.strip().split(".")
    if parts[0] not in (section, "train") or len(parts) < 2 or not all(parts):
        raise error(f"--set {item!r}: the key must start with '{section}.' or 'train.' (e.g. {example})")
    try:
        value = yaml.safe_load(raw)
    except yaml.YAMLError as exc:
        raise error(f"--set {item!r}: value is not valid YAML: {exc}") from None
    return parts, value


def nested_set(data: dict[str, Any], keys: list[str], value: Any, error: type[ConfigError] = TrainConfigError) -> None:
    for key in keys[:-1]:
        data = data.setdefault(key, {})
        if not isinstance(data, dict):
            raise error(f"--set: {'.'.join(keys)}: {key} is not a section")
    data[keys[-1]] = value


def resolve_overrides(config: str | Path, section: str, presets: Sequence[str], ablations: Mapping[str, Mapping],
                      sets: Sequence[str] = (), chosen_ablations: Sequence[str] = (), steps: int | None = None,
                      default_preset: str = "paper", error: type[ConfigError] = TrainConfigError) -> RunOverrides:
    """The preset and overrides a run asks for (`config` names a preset or a YAML file)."""
    name = str(config)
    if name in presets:
        run = RunOverrides(name)
    else:
        path = Path(name)
        if not path.is_file():
            raise error(f"--config {name!r}: neither a preset ({', '.join(presets)}) nor a YAML file")
        try:
            data = yaml.safe_load(path.read_text(encoding="utf-8")) or {}
        except (OSError, yaml.YAMLError) as exc:
            raise error(f"{path}: cannot read the run configuration: {exc}") from None
        if not isinstance(data, dict) or set(data) - {"preset", section, "train"}:
            raise error(f"{path}: expected a mapping with keys preset, {section}, train; got "
                        f"{sorted(data) if isinstance(data, dict) else type(data).__name__}")
        run = RunOverrides(data.get("preset", default_preset), dict(data.get(section) or {}),
                           dict(data.get("train") or {}))
        if run.preset not in presets:
            raise error(f"{path}: unknown preset {run.preset!r}; known: {', '.join(presets)}")
    for ablation in chosen_ablations:
        if ablation not in ablations:
            raise error(f"unknown ablation {ablation!r}; known: {', '.join(ablations)}")
        run.model = merge(run.model, ablations[ablation])
    for item in sets:
        keys, value = parse_set(item, section, error)
        nested_set(run.model if keys[0] == section else run.train, keys[1:], value, error)
    if steps is not None:
        nested_set(run.model, ["optim", "total_steps"], int(steps), error)
    return run
