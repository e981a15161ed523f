"""The Fast DDS profile that carries large messages (camera frames, Observations) in shared memory.

Fast DDS's default shared-memory segment (512 KB) is smaller than one 480x640 RGB-D frame, which
then goes over fragmented UDP (p99 latency in the hundreds of ms). config/fastdds_large_messages.xml
sets a 32 MB segment; Fast DDS reads it from FASTRTPS_DEFAULT_PROFILES_FILE at process start.
"""

from __future__ import annotations

import os
from pathlib import Path

PROFILE_VARIABLES = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")


def large_message_profile() -> Path:
    """The installed profile file (share/ssm_vla_policy/config/fastdds_large_messages.xml)."""
    from ament_index_python.packages import get_package_share_directory

    from ssm_vla_policy.ament import ensure_ament_prefix_path

    ensure_ament_prefix_path()
    path = Path(get_package_share_directory("ssm_vla_policy")) / "config" / "fastdds_large_messages.xml"
    if not path.is_file():
        raise LookupError(f"the Fast DDS profile is not installed at {path}: rebuild with `make setup`")
    return path


def use_large_message_profile(environ: dict[str, str] | None = None) -> str:
    """Point `environ` (default: os.environ) at the profile, unless a profile file is already chosen
    there; return the profile file in force."""
    env = os.environ if environ is None else environ
    for name in PROFILE_VARIABLES:
        if env.get(name):
            return env[name]
    env[PROFILE_VARIABLES[0]] = str(large_message_profile())
    return env[PROFILE_VARIABLES[0]]


_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3  # glibc mallopt parameters (malloc.h)
HEAP_BUFFER_LIMIT = 256 * 1024 * 1024


def keep_large_buffers_in_heap() -> bool:
    """Make glibc serve large blocks (up to 256 MB) from the heap and keep freed memory mapped.

    By default every block above ~128 KB-32 MB is a fresh mmap, unmapped again on free, so each
    1-4 MB image or Observation that rclpy converts or serialises page-faults all of its memory in
    anew: measured 7.5 ms -> 1.9 ms to serialise a 2-camera 480x640 Observation. The price is that
    the process keeps its peak heap. Returns False where glibc is not the C library (no change).
    """
    import ctypes
    import ctypes.util

    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    return bool(mallopt(_M_MMAP_THRESHOLD, HEAP_BUFFER_LIMIT)) and bool(mallopt(_M_TRIM_THRESHOLD, 2 * HEAP_BUFFER_LIMIT))
