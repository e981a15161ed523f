"""Where two `ssm-vla eval --trace` runs of the same chains first part, chain by chain.

    python tools/experiments/trace_diff.py TRACE_DIR_A TRACE_DIR_B     # exit 1 when any chain differs
"""

from __future__ import annotations

import sys
from pathlib import Path

from ssm_vla_policy.eval_trace import compare_trace_dirs


def main(argv: list[str]) -> int:
    if len(argv) != 2:
        print(__doc__, file=sys.stderr)
        return 2
    try:
        found = compare_trace_dirs(Path(argv[0]), Path(argv[1]))
    except FileNotFoundError as exc:
        print(f"trace_diff: {exc}", file=sys.stderr)
        return 2
    for name, where in found.items():
        print(f"{name}: {where or 'identical'}")
    return 1 if any(found.values()) else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
