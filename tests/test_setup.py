"""`make setup` leaves nothing to do when run again (it is idempotent)."""

import subprocess
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def test_make_setup_is_up_to_date_after_setup():
    # `make -q` exits 0 only if every target is up to date: a second `make setup` would do nothing.
    done = subprocess.run(["make", "-q", "setup"], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, "make setup would rebuild something right after a setup"


def test_make_setup_cleans_the_installed_copy_of_every_python_package_of_the_workspace():
    # colcon only adds files: a Python package left out of WS_PY_PACKAGES would keep its moved modules importable.
    line = next(x for x in (REPO / "Makefile").read_text().splitlines() if x.startswith("WS_PY_PACKAGES"))
    listed = set(line.split(":=", 1)[1].split())
    packages = {p.parent.name for p in (REPO / "ros2_ws" / "src").glob("*/setup.py")}
    assert listed == packages
