"""Typed configuration: dataclasses filled from YAML mappings, with errors that name the bad key."""

from __future__ import annotations

import dataclasses
import types
import typing
from pathlib import Path
from typing import Any, TypeVar

import yaml

T = TypeVar("T")


class ConfigError(ValueError):
    """A configuration file or mapping does not match its dataclass."""


def from_mapping(cls: type[T], data: typing.Mapping[str, Any], where: str = "config") -> T:
    """Build dataclass `cls` from `data`, recursing into nested dataclasses.

    Unknown keys and values of the wrong type raise ConfigError naming `where` and the key, so a
    typo in a YAML file fails loudly instead of being silently ignored.
    """
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"{cls!r} is not a dataclass")
    if not isinstance(data, typing.Mapping):
        raise ConfigError(f"{where}: expected a mapping, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {', '.join(map(str, unknown))}; known: {', '.join(fields)}")
    values = {name: _coerce(hints[name], value, f"{where}.{name}") for name, value in data.items()}
    try:
        return cls(**values)
    except TypeError as exc:  # a required field without a default is missing
        raise ConfigError(f"{where}: {exc}") from None


def param(default: Any = dataclasses.MISSING, doc: str = "", *, bounds: tuple[float, float] | None = None,
          choices: tuple[str, ...] | None = None, run_time: bool = False,
          default_factory: Any = dataclasses.MISSING) -> Any:
    """A dataclass field that is also a node parameter, declared once: its default, what it means (`doc`, the
    parameter's description), its inclusive range (`bounds`, checked by `check_bounds` and shown by
    `ros2 param describe`), the values it may take (`choices`), and whether the node applies it at run time
    (`run_time`; every other parameter is read-only, as the nodes read them once)."""
    metadata: dict[str, Any] = {"doc": doc, "run_time": run_time}
    if bounds is not None:
        metadata["bounds"] = (bounds[0], bounds[1])
    if choices is not None:
        metadata["choices"] = tuple(choices)
    return dataclasses.field(default=default, default_factory=default_factory, metadata=metadata)


def bounded(default: float, low: float, high: float, doc: str = "") -> Any:
    """A dataclass field holding a number that must lie in [low, high] (check with `check_bounds`): `param` with
    bounds."""
    return param(default, doc, bounds=(low, high))


def mirror(cls: type, name: str, doc: str | None = None) -> Any:
    """A field with the default, range, choices and description of field `name` of config dataclass `cls`, for a
    node's parameters that set that config (the fact stays in one place). `doc` replaces the description."""
    source = next((f for f in dataclasses.fields(cls) if f.name == name), None)
    if source is None:
        raise TypeError(f"{cls.__name__} has no field {name!r}")
    metadata = dict(source.metadata)
    if doc is not None:
        metadata["doc"] = doc
    return dataclasses.field(default=source.default, default_factory=source.default_factory, metadata=metadata)


def check_bounds(obj: Any, where: str) -> None:
    """Raise ConfigError naming the first field of `obj` outside its `bounds` (NaN is outside) or its `choices`."""
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if "bounds" in f.metadata:
            low, high = f.metadata["bounds"]
            if not low <= value <= high:
                raise ConfigError(f"{where} {f.name} must be in [{low:g}, {high:g}], got {value}")
        if "choices" in f.metadata and value not in f.metadata["choices"]:
            raise ConfigError(f"{where} {f.name} must be one of {', '.join(map(repr, f.metadata['choices']))}, "
                              f"got {value!r}")


@dataclasses.dataclass(frozen=True)
class ParameterInfo:
    """One node parameter as the field that declares it says."""

    name: str
    default: Any  # ROS form: tuples become lists
    description: str
    bounds: tuple[float, float] | None
    choices: tuple[str, ...] | None
    run_time: bool


def parameters_of(cls: type) -> tuple[ParameterInfo, ...]:
    """The parameters a node declares from its parameters dataclass `cls`: every field, each with a description."""
    out = []
    for f in dataclasses.fields(cls):
        if not f.metadata.get("doc"):
            raise TypeError(f"{cls.__name__}.{f.name} has no description: declare it with param(..., doc)")
        default = f.default_factory() if f.default is dataclasses.MISSING else f.default
        out.append(ParameterInfo(f.name, list(default) if isinstance(default, tuple) else default, f.metadata["doc"],
                                 f.metadata.get("bounds"), f.metadata.get("choices"), f.metadata.get("run_time",
                                                                                                     False)))
    return tuple(out)


def _number(value: float) -> str:
    return str(value) if isinstance(value, int) else f"{value:g}"


def parameters_markdown(nodes: typing.Mapping[str, type]) -> str:
    """The parameter table of each node ({node name: parameters dataclass}), as docs quote it."""
    lines = []
    for node, cls in nodes.items():
        lines += [f"### `{node}`", "", "| parameter | default | range | set at run time | description |",
                  "|---|---|---|---|---|"]
        for info in parameters_of(cls):
            span = (f"[{_number(info.bounds[0])}, {_number(info.bounds[1])}]" if info.bounds else
                    ", ".join(f"`{c!r}`" for c in info.choices) if info.choices else "")
            lines.append(f"| `{info.name}` | `{info.default!r}` | {span} | {'yes' if info.run_time else 'no'} | "
                         f"{info.description} |")
        lines.append("")
    return "\n".join(lines)


def load_yaml(cls: type[T], path: str | Path) -> T:
    """Load dataclass `cls` from a YAML file."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8")) or {}
    except (OSError, yaml.YAMLError) as exc:
        raise ConfigError(f"{path}: cannot read configuration: {exc}") from None
    return from_mapping(cls, data, where=str(path))


def to_mapping(obj: Any) -> dict[str, Any]:
    """Plain-dict form of a config dataclass (tuples become lists), ready for YAML or JSON."""
    return _plain(dataclasses.asdict(obj))


def dotted_get(obj: Any, dotted: str) -> Any:
    """obj.a.b.c for "a.b.c"."""
    value: Any = obj
    for part in dotted.split("."):
        value = getattr(value, part)
    return value


def field_mismatches(saved: Any, requested: Any, fields: typing.Iterable[str]) -> list[str]:
    """'field: checkpoint X, requested Y' for every dotted field on which two configs differ."""
    return [f"{name}: checkpoint {dotted_get(saved, name)!r}, requested {dotted_get(requested, name)!r}"
            for name in fields if dotted_get(saved, name) != dotted_get(requested, name)]


def _plain(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


def _coerce(hint: Any, value: Any, where: str) -> Any:
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if hint is Any:
        return value
    if dataclasses.is_dataclass(hint):
        return from_mapping(hint, value, where)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for option in (a for a in args if a is not type(None)):
            try:
                return _coerce(option, value, where)
            except ConfigError as exc:
                errors.append(str(exc))
        raise ConfigError(errors[0] if len(errors) == 1 else f"{where}: {value!r} matches none of {hint}")
    if origin in (tuple, list):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: expected a list, got {type(value).__name__}")
        item = args[0] if args else Any
        items = [_coerce(item, v, f"{where}[{i}]") for i, v in enumerate(value)]
        return tuple(items) if origin is tuple else items
    if origin is dict:
        if not isinstance(value, typing.Mapping):
            raise ConfigError(f"{where}: expected a mapping, got {type(value).__name__}")
        key_t, val_t = args if args else (Any, Any)
        return {_coerce(key_t, k, where): _coerce(val_t, v, f"{where}.{k}") for k, v in value.items()}
    if hint is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if isinstance(hint, type):
        if hint is not bool and isinstance(value, bool):
            raise ConfigError(f"{where}: expected {hint.__name__}, got bool")
        if not isinstance(value, hint):
            raise ConfigError(f"{where}: expected {hint.__name__}, got {type(value).__name__} ({value!r})")
    return value
