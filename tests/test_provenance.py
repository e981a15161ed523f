"""A result names the code that produced it: the checkout's commit, marked when tracked files were changed."""

from __future__ import annotations

import subprocess
from pathlib import Path

from ssm_vla.provenance import NOT_RECORDED, UNKNOWN, code_revision, revisions_of


def git(checkout: Path, *args: str) -> str:
    return subprocess.run(["git", "-C", str(checkout), *args], check=True, capture_output=True, text=True).stdout


def checkout_with_a_commit(tmp_path: Path) -> Path:
    repo = tmp_path / "repo"
    repo.mkdir()
    git(repo, "init", "-q")
    (repo / "policy.py").write_text("gain = 1\n")
    git(repo, "add", "policy.py")
    git(repo, "-c", "user.name=t", "-c", "user.email=t@example.com", "commit", "-q", "-m", "first")
    return repo


def test_a_clean_checkout_is_named_by_its_commit(tmp_path):
    repo = checkout_with_a_commit(tmp_path)
    assert code_revision(repo) == git(repo, "rev-parse", "--short=12", "HEAD").strip()


def test_a_checkout_with_changed_tracked_files_is_marked_dirty(tmp_path):
    repo = checkout_with_a_commit(tmp_path)
    (repo / "policy.py").write_text("gain = 2\n")
    assert code_revision(repo) == git(repo, "rev-parse", "--short=12", "HEAD").strip() + "+dirty"


def test_an_untracked_file_does_not_make_a_checkout_dirty(tmp_path):
    # run outputs (an eval's --out, a venv) often live inside the checkout
    repo = checkout_with_a_commit(tmp_path)
    (repo / "notes.txt").write_text("scratch\n")
    assert not code_revision(repo).endswith("+dirty")


def test_code_outside_a_git_checkout_is_unknown(tmp_path):
    assert code_revision(tmp_path) == UNKNOWN


def test_a_resumed_result_lists_every_revision_its_records_came_from():
    records = [{"code": "bbb"}, {"code": "aaa"}, {"code": "bbb"}, {}]  # the last one journalled before "code" existed
    assert revisions_of(records) == ["aaa", "bbb", NOT_RECORDED]
