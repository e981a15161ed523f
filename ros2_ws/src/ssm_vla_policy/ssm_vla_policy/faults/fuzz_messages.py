"""Bad messages, swept: every field of a message times every corruption class that fits its type, then seeded
random combinations of them, each judged against the code that validates it.

ROS-free: a message is anything with `get_fields_and_field_types()` (the generated ROS Python classes, which
import without rclpy). A corruption the message class itself refuses to hold (a uint32 set to -1, a float64[9]
given 8 values) is counted as *unrepresentable*: no publisher can put it on the wire, so no node can get it.

The judgement of one case (see `judge`):
    accepted       the validator took it and what it made of it is well-formed (finite, in its limits)
    refused        refused by the validator's documented refusal, in a text naming the field or the cause
    unnamed        refused, but the text names neither the corrupted field nor the cause
    bad_output     accepted, and what came out is not well-formed (NaN, out of limits, wrong shape)
    crashed        an exception other than the documented refusal escaped
    slow           took longer than the case budget (a control loop waiting on it would stall)
"""

from __future__ import annotations

import copy
import math
import random
import signal
import time
from collections import Counter
from collections.abc import Callable, Iterable, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

OUTCOMES = ("accepted", "refused", "unnamed", "bad_output", "crashed", "slow", "unrepresentable")
DEFECTS = ("unnamed", "bad_output", "crashed", "slow")
HUGE = 1e30
HUGE_COUNT = 10_000_000  # elements of a "huge size" array: 40-80 MB, what a broken publisher can send
HUGE_SIDE = 20_000  # pixels of a "huge" image header (20000x20000 rgb8 would be 1.2 GB of data)
_FLOATS = ("float", "double", "float32", "float64")
_INT_RANGES = {"int8": (-(2**7), 2**7 - 1), "uint8": (0, 2**8 - 1), "octet": (0, 255), "byte": (0, 255),
               "int16": (-(2**15), 2**15 - 1), "uint16": (0, 2**16 - 1), "int32": (-(2**31), 2**31 - 1),
               "uint32": (0, 2**32 - 1), "int64": (-(2**63), 2**63 - 1), "uint64": (0, 2**64 - 1)}
# Values a field of this name can wrongly hold (beyond what its type gives): the encodings drivers publish and
# some nobody does, action spaces of the wrong dimension, camera names the stack does not have.
NAMED_VALUES: dict[str, tuple[str, ...]] = {
    "encoding": ("", "bgr8", "rgba8", "mono8", "mono16", "16UC1", "32FC1", "rgb8", "jpeg", "8UC3", "bayer_rggb8"),
    "action_space": ("", "no_such_space", "joint_absolute@1", "ee_absolute@1", "ee_delta@2", "ee_delta"),
    "distortion_model": ("", "equidistant"),
}


class Unrepresentable(Exception):
    """The message class refused the value: it can never arrive on a topic."""


@dataclass(frozen=True)
class Corruption:
    field: str  # dotted path with indices: "cameras[0].rgb.encoding"; "" for the message as a whole
    kind: str  # the corruption class: "nan", "empty", "huge_size", "encoding=bgr8", ...
    apply: Callable[[Any], None] = field(compare=False, repr=False)  # mutates the message in place


@dataclass(frozen=True)
class Case:
    target: str
    corruptions: tuple[Corruption, ...]

    @property
    def kind(self) -> str:
        """The corruption class the counts are kept under ("combo" for a random combination)."""
        return self.corruptions[0].kind if len(self.corruptions) == 1 else "combo"

    @property
    def label(self) -> str:
        return " + ".join(f"{c.field or '<message>'}:{c.kind}" for c in self.corruptions)


@dataclass
class Verdict:
    case: Case
    outcome: str  # one of OUTCOMES
    text: str  # the refusal, the exception, or the problem with the output
    seconds: float = 0.0


# ------------------------------------------------------------------------------------------------ fields

def _fields(msg: Any) -> dict[str, str]:
    return dict(msg.get_fields_and_field_types())


def _is_message(value: Any) -> bool:
    return hasattr(value, "get_fields_and_field_types")


def _resolve(msg: Any, path: str) -> tuple[Any, str | int]:
    """The object holding the last part of `path`, and that part (attribute name or list index)."""
    parts = path.replace("]", "").replace("[", ".").split(".")
    obj = msg
    for part in parts[:-1]:
        obj = obj[int(part)] if part.isdigit() else getattr(obj, part)
    last = parts[-1]
    return obj, int(last) if last.isdigit() else last


def get_field(msg: Any, path: str) -> Any:
    if not path:
        return msg
    obj, key = _resolve(msg, path)
    return obj[key] if isinstance(key, int) else getattr(obj, key)


def _wire_problem(type_: str, value: Any) -> str | None:
    """Why a value of a field of ROS type `type_` cannot be serialised (None: it can). The generated classes
    check only when asked to (check_fields); the serialiser always does."""
    fixed = type_.endswith("]") and not type_.startswith("sequence<")
    if fixed or type_.startswith("sequence<"):
        if isinstance(value, (str, bytes)) and not type_.endswith("<uint8>") and "uint8[" not in type_ \
                and "octet" not in type_:
            return None if not isinstance(value, str) else "a string is not an array"
        count = len(value)
        if fixed and count != int(type_.split("[")[1].rstrip("]")):
            return f"{count} values for {type_}"
        if "," in type_ and count > int(type_.rsplit(",", 1)[1].rstrip(">").strip()):
            return f"{count} values for {type_}"
        element = _element_type(type_)
        if element in _INT_RANGES and not isinstance(value, (bytes, bytearray)):
            lo, hi = _INT_RANGES[element]
            if any(not lo <= int(v) <= hi for v in value):
                return f"a value outside [{lo}, {hi}] in {type_}"
        return None
    if type_ in _INT_RANGES:
        lo, hi = _INT_RANGES[type_]
        return None if isinstance(value, int) and lo <= value <= hi else f"{value!r} is not a {type_}"
    return None


def set_field(msg: Any, path: str, value: Any) -> None:
    """Set a field; Unrepresentable when the value cannot go on the wire (the class or the serialiser refuse it)."""
    obj, key = _resolve(msg, path)
    if isinstance(key, str) and _is_message(obj):
        problem = _wire_problem(_fields(obj).get(key, ""), value)
        if problem:
            raise Unrepresentable(f"{path}: {problem}")
    try:
        if isinstance(key, int):
            obj[key] = value
        else:
            setattr(obj, key, value)
    except (AssertionError, TypeError, ValueError, OverflowError) as exc:
        raise Unrepresentable(f"{path}: {type(exc).__name__}: {str(exc)[:120]}") from None


def leaf_fields(msg: Any, prefix: str = "", max_elements: int = 2) -> list[tuple[str, str]]:
    """(path, ROS type) of every field to corrupt: scalars, strings, arrays, stamps and durations, and the
    sequences of messages themselves; nested messages are entered (the first `max_elements` of a sequence)."""
    out: list[tuple[str, str]] = []
    for name, type_ in _fields(msg).items():
        path = f"{prefix}{name}"
        value = getattr(msg, name)
        if type_ in ("builtin_interfaces/Time", "builtin_interfaces/Duration"):
            out.append((path, type_))
        elif type_.startswith("sequence<") and "/" in type_:
            out.append((path, type_))
            for i, element in enumerate(list(value)[:max_elements]):
                out += leaf_fields(element, f"{path}[{i}].", max_elements)
        elif _is_message(value):
            out += leaf_fields(value, f"{path}.", max_elements)
        else:
            out.append((path, type_))
    return out


def _element_type(type_: str) -> str:
    """'sequence<double>' -> 'double', 'double[9]' -> 'double', 'sequence<string, 5>' -> 'string'."""
    if type_.startswith("sequence<"):
        return type_[len("sequence<"):-1].split(",")[0].strip()
    return type_.split("[")[0]


def _setter(path: str, make: Callable[[Any], Any]) -> Callable[[Any], None]:
    return lambda msg: set_field(msg, path, make(get_field(msg, path)))


def _array_corruptions(path: str, element: str, rng: random.Random) -> list[tuple[str, Callable[[Any], Any]]]:
    def at_random(values: list, bad: Any) -> list:
        values = list(values)
        if values:
            values[rng.randrange(len(values))] = bad
        else:
            values = [bad]
        return values

    classes: list[tuple[str, Callable[[Any], Any]]] = [
        ("empty", lambda v: []),
        ("short", lambda v: list(v)[:-1]),
        ("long", lambda v: [*list(v), list(v)[-1] if len(v) else 0]),
    ]
    if element in _FLOATS:
        classes += [
            ("nan", lambda v: at_random(v, math.nan)), ("+inf", lambda v: at_random(v, math.inf)),
            ("-inf", lambda v: at_random(v, -math.inf)), ("huge", lambda v: at_random(v, HUGE)),
            ("-huge", lambda v: at_random(v, -HUGE)),
            ("all_nan", lambda v: [math.nan] * max(1, len(v))),
            ("huge_size", lambda v: [0.0] * HUGE_COUNT),
        ]
    elif element in _INT_RANGES:
        lo, hi = _INT_RANGES[element]
        classes += [("max", lambda v: at_random(v, hi)), ("huge_size", lambda v: bytes(HUGE_COUNT) if hi == 255
                                                           else [0] * HUGE_COUNT)]
        if lo < 0:
            classes.append(("min", lambda v: at_random(v, lo)))
    elif element == "string":
        classes += [
            ("duplicate", lambda v: [*list(v)[:-1], next(iter(v))] if len(v) > 1 else [*list(v), *list(v)]),
            ("renamed", lambda v: ["no_such_name", *list(v)[1:]]),
            ("reversed", lambda v: list(v)[::-1]),
            ("blank", lambda v: [""] * len(v)),
            ("huge_size", lambda v: [f"x{i}" for i in range(100_000)]),
        ]
    return classes


def corruptions_for(path: str, type_: str, rng: random.Random) -> list[Corruption]:
    """Every corruption class that fits one field of type `type_` (a ROS type string)."""
    leaf = path.rsplit(".", 1)[-1].split("[")[0]
    made: list[tuple[str, Callable[[Any], None]]] = []
    if type_ == "builtin_interfaces/Time":
        for kind, (sec, nanosec) in {"zero": (0, 0), "far_future": (2**31 - 1, 0), "far_past": (1, 0),
                                     "negative": (-1, 0), "nanosec_overflow": (100, 2**32 - 1)}.items():
            made.append((kind, lambda m, s=sec, n=nanosec: (set_field(m, f"{path}.sec", s),
                                                            set_field(m, f"{path}.nanosec", n))))
    elif type_ == "builtin_interfaces/Duration":
        for kind, (sec, nanosec) in {"zero": (0, 0), "negative": (-1, 0), "huge": (2**31 - 1, 0),
                                     "nanosec_overflow": (0, 2**32 - 1)}.items():
            made.append((kind, lambda m, s=sec, n=nanosec: (set_field(m, f"{path}.sec", s),
                                                            set_field(m, f"{path}.nanosec", n))))
    elif type_.startswith("sequence<") and "/" in type_:  # a sequence of messages
        made += [("empty", _setter(path, lambda v: [])),
                 ("duplicate", _setter(path, lambda v: [*list(v), copy.deepcopy(next(iter(v)))] if len(v) else [])),
                 ("dropped_first", _setter(path, lambda v: list(v)[1:])),
                 ("reversed", _setter(path, lambda v: list(v)[::-1]))]
    elif type_.startswith("sequence<") or type_.endswith("]"):
        made += [(kind, _setter(path, make)) for kind, make in _array_corruptions(path, _element_type(type_), rng)]
    elif type_ in _FLOATS:
        made += [(kind, _setter(path, lambda v, x=x: x)) for kind, x in
                 (("nan", math.nan), ("+inf", math.inf), ("-inf", math.inf * -1), ("huge", HUGE), ("-huge", -HUGE),
                  ("zero", 0.0), ("negative", -1.0))]
    elif type_ in _INT_RANGES:
        lo, hi = _INT_RANGES[type_]
        values = [("zero", 0), ("one", 1), ("max", hi), ("off_by_one", None)]
        if lo < 0:
            values.append(("min", lo))
        if leaf in ("width", "height"):
            values.append(("huge", HUGE_SIDE))
        for kind, x in values:
            make = (lambda v: v + 1 if v < hi else v - 1) if x is None else (lambda v, x=x: x)
            made.append((kind, _setter(path, make)))
    elif type_ == "boolean":
        made.append(("flipped", _setter(path, lambda v: not v)))
    elif type_ in ("string", "wstring") or type_.startswith("string<"):
        made += [("empty", _setter(path, lambda v: "")), ("garbage", _setter(path, lambda v: "\x00?garbage\x7f")),
                 ("huge_size", _setter(path, lambda v: "x" * 1_000_000)),
                 ("unicode", _setter(path, lambda v: v + "\u00e9\u2603"))]
        made += [(f"{leaf}={x or 'empty'}", _setter(path, lambda v, x=x: x)) for x in NAMED_VALUES.get(leaf, ())
                 if x]
    return [Corruption(path, kind, apply) for kind, apply in made]


def _join(path: str, name: str) -> str:
    return f"{path}.{name}" if path else name


def image_corruptions(path: str) -> list[Corruption]:
    """Corruptions of a sensor_msgs/Image as a whole: sizes that do not fit the data."""
    def huge_header(m: Any) -> None:
        set_field(m, _join(path, "height"), HUGE_SIDE)
        set_field(m, _join(path, "width"), HUGE_SIDE)
        set_field(m, _join(path, "step"), 3 * HUGE_SIDE)

    def swapped(m: Any) -> None:
        image = get_field(m, path)
        h, w = image.height, image.width
        bpp = image.step // max(1, w)
        set_field(m, _join(path, "height"), w)
        set_field(m, _join(path, "width"), h)
        set_field(m, _join(path, "step"), bpp * h)

    def doubled_width(m: Any) -> None:
        image = get_field(m, path)
        set_field(m, _join(path, "width"), 2 * image.width)
        set_field(m, _join(path, "step"), 2 * image.step)

    def padded_step(m: Any) -> None:  # a valid image with row padding: must be accepted, and decoded right
        image = get_field(m, path)
        rows = bytes(image.data)
        step = image.step
        padded = b"".join(rows[i * step:(i + 1) * step] + b"\x00" * 4 for i in range(image.height))
        set_field(m, _join(path, "step"), step + 4)
        set_field(m, _join(path, "data"), padded)

    return [Corruption(path, "huge_header_few_bytes", huge_header),
            Corruption(path, "width_height_swapped", swapped),
            Corruption(path, "data_for_half_width", doubled_width),
            Corruption(path, "padded_step", padded_step)]


def image_paths(msg: Any, prefix: str = "", max_elements: int = 2) -> list[str]:
    """Paths of every sensor_msgs/Image inside msg (msg itself: "")."""
    fields = _fields(msg)
    if {"encoding", "height", "width", "step", "data"} <= set(fields):
        return [prefix.rstrip(".")]
    out: list[str] = []
    for name, type_ in fields.items():
        value = getattr(msg, name)
        if type_.startswith("sequence<") and "/" in type_:
            for i, element in enumerate(list(value)[:max_elements]):
                out += image_paths(element, f"{prefix}{name}[{i}].", max_elements)
        elif _is_message(value):
            out += image_paths(value, f"{prefix}{name}.", max_elements)
    return out


# ----------------------------------------------------------------------------------------------- the sweep

def grid(valid: Any, target: str, seed: int = 0) -> list[Case]:
    """The deterministic part: one case per (field, corruption class) of `valid`."""
    rng = random.Random(f"{seed}:{target}")
    corruptions: list[Corruption] = []
    for path, type_ in leaf_fields(valid):
        corruptions += corruptions_for(path, type_, rng)
    for path in image_paths(valid):
        corruptions += image_corruptions(path)
    return [Case(target, (c,)) for c in corruptions]


def combinations(cases: Sequence[Case], count: int, seed: int = 0, most: int = 4) -> list[Case]:
    """`count` seeded random combinations of 2..most corruptions of distinct fields, drawn from `cases`."""
    rng = random.Random(f"{seed}:combo:{cases[0].target if cases else ''}")
    singles = [c.corruptions[0] for c in cases if len(c.corruptions) == 1]
    out: list[Case] = []
    while singles and len(out) < count:
        picked: dict[str, Corruption] = {}
        for _ in range(rng.randint(2, most)):
            c = rng.choice(singles)
            if c.kind == "huge_size" or any(c.field.startswith(p) or p.startswith(c.field) for p in picked):
                continue  # a field and a part of it would undo each other; huge sizes are slow, swept singly
            picked[c.field] = c
        if len(picked) >= 2:
            out.append(Case(cases[0].target, tuple(picked.values())))
    return out


def corrupted(factory: Callable[[], Any], case: Case) -> Any:
    """A fresh valid message with the case's corruptions applied; Unrepresentable if the class refuses one."""
    msg = factory()
    for corruption in case.corruptions:
        corruption.apply(msg)
    return msg


class _CaseTimeout(Exception):
    pass


@contextmanager
def _time_limit(seconds: float):
    """Interrupt a case that runs past `seconds` (main thread only; elsewhere cases run unbounded)."""
    try:
        previous = signal.signal(signal.SIGALRM, lambda *_: (_ for _ in ()).throw(_CaseTimeout()))
    except ValueError:  # not the main thread
        yield
        return
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


def names_input(text: str, case: Case, aliases: dict[str, tuple[str, ...]]) -> bool:
    """Whether a refusal names one of the corrupted fields (a part of its path, or an alias of it: the words a
    validator uses for that field, e.g. 'old'/'future' for a chunk's stamp)."""
    lowered = text.lower()
    for corruption in case.corruptions:
        words: list[str] = []
        for prefix, names in aliases.items():
            if not prefix or corruption.field == prefix or corruption.field.startswith(prefix + ".") or \
                    corruption.field.startswith(prefix + "["):
                words += names
        parts = [p for p in corruption.field.replace("]", "").replace("[", ".").split(".") if p and not p.isdigit()]
        words += [p for p in parts if p not in ("header", "data", "msg")] + [p.replace("_", " ") for p in parts]
        if any(w.lower() in lowered for w in words if w):
            return True
    return False


@dataclass
class Target:
    """One validation path of a node: a valid message, the function the node runs on it, and its refusal.

    run(msg) returns None when the message was accepted and its result is well-formed, a string starting
    "bad output: " when accepted and the result is not, and raises `refusal` when refused. Anything else
    it raises is a crash.
    """

    name: str
    message: str  # the ROS type, e.g. "ssm_vla_msgs/ActionChunk"
    factory: Callable[[], Any]
    run: Callable[[Any], str | None]
    refusal: tuple[type[BaseException], ...]
    aliases: dict[str, tuple[str, ...]] = field(default_factory=dict)
    extra: Callable[[], list[Case]] = field(default=list)  # target-specific compound cases


def judge(target: Target, case: Case, budget_s: float = 2.0) -> Verdict:
    started = time.perf_counter()
    try:
        msg = corrupted(target.factory, case)
    except Unrepresentable as exc:
        return Verdict(case, "unrepresentable", str(exc))
    started = time.perf_counter()
    try:
        with _time_limit(budget_s * 5):
            problem = target.run(msg)
    except _CaseTimeout:
        return Verdict(case, "slow", f"still running after {budget_s * 5:g} s: interrupted", budget_s * 5)
    except target.refusal as exc:
        took = time.perf_counter() - started
        text = str(exc)
        if took > budget_s:
            return Verdict(case, "slow", f"refused after {took:.2f} s: {text}", took)
        return Verdict(case, "refused" if names_input(text, case, target.aliases) else "unnamed", text, took)
    except Exception as exc:  # noqa: BLE001 -- what the sweep is looking for: any other exception is a crash
        return Verdict(case, "crashed", f"{type(exc).__name__}: {exc}"[:500], time.perf_counter() - started)
    took = time.perf_counter() - started
    if problem:
        return Verdict(case, "bad_output", problem, took)
    if took > budget_s:
        return Verdict(case, "slow", f"accepted after {took:.2f} s", took)
    return Verdict(case, "accepted", "", took)


def cases_of(target: Target, seed: int = 0, combos: int = 50) -> list[Case]:
    singles = grid(target.factory(), target.name, seed) + target.extra()
    return singles + combinations(singles, combos, seed)


def sweep(targets: Iterable[Target], seed: int = 0, combos: int = 50, budget_s: float = 2.0,
          progress: Callable[[str], None] | None = None) -> list[Verdict]:
    verdicts: list[Verdict] = []
    for target in targets:
        cases = cases_of(target, seed, combos)
        if progress:
            progress(f"{target.name}: {len(cases)} cases")
        verdicts += [judge(target, case, budget_s) for case in cases]
    return verdicts


def table(verdicts: Iterable[Verdict]) -> dict[str, dict[str, dict[str, Any]]]:
    """{target: {corruption class: {outcome: count, ..., "example": first refusal or defect text}}}."""
    out: dict[str, dict[str, dict[str, Any]]] = {}
    for v in verdicts:
        row = out.setdefault(v.case.target, {}).setdefault(v.case.kind, {"example": "", "defect": ""})
        row[v.outcome] = row.get(v.outcome, 0) + 1
        if v.outcome == "refused" and not row["example"]:
            row["example"] = v.text
        if v.outcome in DEFECTS and not row["defect"]:
            row["defect"] = f"{v.case.label}: {v.outcome}: {v.text}"
    return out


def totals(verdicts: Iterable[Verdict]) -> Counter:
    return Counter(v.outcome for v in verdicts)
