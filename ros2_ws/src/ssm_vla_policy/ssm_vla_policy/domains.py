"""ROS domain ids that no other process on this machine holds (an flock per id), for graphs run side by side.

Tests claim one per pytest process; `ssm-vla eval --workers K` one per extra graph. ROS-free: it must run
before rclpy is imported, since the domain id is read when a context starts.
"""

from __future__ import annotations

import fcntl
import os
import tempfile
from pathlib import Path

_held = []  # open lock files: a claim lasts as long as this process


def claim_domain_id(avoid: tuple[int, ...] = ()) -> int:
    lock_dir = Path(tempfile.gettempdir()) / "ssm-vla-ros-domain-locks"
    lock_dir.mkdir(exist_ok=True)
    # Ids 1..101 work with Fast DDS's default port mapping; 0 is left to whatever runs untested.
    start = os.getpid() % 101
    for i in range(101):
        domain = 1 + (start + i) % 101
        if domain in avoid:
            continue
        handle = open(lock_dir / f"{domain}.lock", "w")  # noqa: SIM115 (held while the claim lasts)
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.close()
            continue
        _held.append(handle)
        return domain
    raise RuntimeError(f"all ROS domain ids 1..101 are held by other processes ({lock_dir})")
