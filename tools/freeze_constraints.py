"""Print constraints.txt: every installed distribution pinned, minus this repository's own."""

import importlib.metadata
import sys

OWN = {"ssm-vla-models", "ssm_vla_policy", "piper_sim_bridge", "ssm_vla_msgs", "piper_msgs", "pip"}
HEADER = """\
# Every pinned version, direct and transitive: `pip install -r requirements.txt -c constraints.txt`.
# Regenerate with `make freeze` after changing requirements.txt. torch==2.13.0 is the CPU build here;
# a CUDA build of the same version (2.13.0+cuXXX) satisfies the same pin (README, "GPU torch")."""


def main() -> int:
    pins = {}
    for dist in importlib.metadata.distributions():
        name = dist.metadata["Name"]
        if name is None or name.replace("_", "-").lower() in {o.replace("_", "-").lower() for o in OWN}:
            continue
        # A local build tag (+cpu) would stop a CUDA build of the same release from satisfying the pin.
        pins[name.lower()] = f"{name}=={dist.version.split('+')[0]}"
    print(HEADER)
    for key in sorted(pins):
        print(pins[key])
    return 0


if __name__ == "__main__":
    sys.exit(main())
