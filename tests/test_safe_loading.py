"""Nothing unsafe is ever loaded: no code path can run code hidden in a weights file, a dataset or a YAML file.

The whole source tree is read as Python syntax (nothing is imported or run): every torch.load must say
weights_only=True; pickle is used only through unpicklers that allow a fixed set of classes; yaml only
through its safe loader; numpy never with allow_pickle=True.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SOURCES = sorted(p for root in ("models", "ros2_ws/src", "tools", "tests") for p in (REPO / root).rglob("*.py")
                 if "/build/" not in str(p) and "/install/" not in str(p))
# Unpicklers that override find_class with an allow-list: what they may build is fixed.
ALLOW_LISTED_UNPICKLERS = {"NumpyOnlyUnpickler"}


def _name(node: ast.AST) -> str:
    """Dotted name of a call's target: torch.load, pickle.Unpickler, yaml.load ..."""
    if isinstance(node, ast.Attribute):
        return f"{_name(node.value)}.{node.attr}"
    if isinstance(node, ast.Name):
        return node.id
    return ""


def _keyword(call: ast.Call, name: str):
    found = next((k.value for k in call.keywords if k.arg == name), None)
    return found.value if isinstance(found, ast.Constant) else found


def unsafe_loads(tree: ast.AST) -> list[str]:
    problems = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ClassDef):
            bases = {_name(b) for b in node.bases}
            if "pickle.Unpickler" in bases and node.name not in ALLOW_LISTED_UNPICKLERS:
                problems.append(f"line {node.lineno}: unpickler {node.name} is not allow-listed")
            continue
        if not isinstance(node, ast.Call):
            continue
        target = _name(node.func)
        if target == "torch.load" and _keyword(node, "weights_only") is not True:
            problems.append(f"line {node.lineno}: torch.load without weights_only=True")
        elif target in ("pickle.load", "pickle.loads", "pickle.Unpickler", "dill.load", "cloudpickle.load"):
            problems.append(f"line {node.lineno}: {target} (use safetensors, JSON, or an allow-listed unpickler)")
        elif target in ("yaml.unsafe_load", "yaml.full_load", "yaml.load_all", "yaml.unsafe_load_all"):
            problems.append(f"line {node.lineno}: {target}")
        elif target == "yaml.load" and _name(node.args[1] if len(node.args) > 1 else _keyword(node, "Loader")) not in (
                "yaml.SafeLoader", "yaml.CSafeLoader", "SafeLoader"):
            problems.append(f"line {node.lineno}: yaml.load without SafeLoader")
        elif target in ("np.load", "numpy.load") and _keyword(node, "allow_pickle") is not False and \
                _keyword(node, "allow_pickle") is not None:
            problems.append(f"line {node.lineno}: {target} with allow_pickle")
    return problems


def test_the_scanner_finds_each_unsafe_load():
    bad = ast.parse("import torch, pickle, yaml, numpy as np\n"
                    "torch.load(f)\ntorch.load(f, weights_only=False)\npickle.loads(b)\nyaml.load(s)\n"
                    "yaml.full_load(s)\nnp.load(f, allow_pickle=True)\nclass U(pickle.Unpickler): pass\n")
    assert len(unsafe_loads(bad)) == 7
    good = ast.parse("torch.load(f, map_location='cpu', weights_only=True)\nyaml.safe_load(s)\n"
                     "yaml.load(s, Loader=yaml.SafeLoader)\nnp.load(f)\n")
    assert unsafe_loads(good) == []


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: str(p.relative_to(REPO)))
def test_no_source_file_loads_anything_unsafely(path):
    assert unsafe_loads(ast.parse(path.read_text(encoding="utf-8"), str(path))) == []
