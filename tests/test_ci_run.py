""".ci/run fails when `make test` leaves the clone dirty and names what changed."""

import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _repo(tmp_path: Path, test_recipe: str) -> Path:
    if shutil.which("git") is None or shutil.which("make") is None:
        pytest.skip("needs git and make")
    repo = tmp_path / "clone"
    (repo / ".ci").mkdir(parents=True)
    shutil.copy(ROOT / ".ci" / "run", repo / ".ci" / "run")
    (repo / "Makefile").write_text(f"test:\n\t{test_recipe}\n")
    (repo / "tracked.txt").write_text("v1\n")
    (repo / ".gitignore").write_text("ignored/\n")
    env = {"GIT_AUTHOR_NAME": "t", "GIT_AUTHOR_EMAIL": "t@t", "GIT_COMMITTER_NAME": "t", "GIT_COMMITTER_EMAIL": "t@t"}
    for cmd in (["git", "init", "-q"], ["git", "add", "-A"], ["git", "commit", "-qm", "init"]):
        subprocess.run(cmd, cwd=repo, check=True, env={**env, "PATH": "/usr/bin:/bin"})
    return repo


def _run(repo: Path) -> subprocess.CompletedProcess:
    return subprocess.run(["bash", str(repo / ".ci" / "run")], cwd=repo, capture_output=True, text=True, timeout=60)


def test_dirty_after_tests_fails_and_says_what(tmp_path):
    repo = _repo(tmp_path, "echo v2 > tracked.txt")
    r = _run(repo)
    assert r.returncode == 1 and "dirty after make test" in r.stderr and "tracked.txt" in r.stderr
    repo2 = _repo(tmp_path / "b", "touch stray.png")
    r = _run(repo2)
    assert r.returncode == 1 and "?? stray.png" in r.stderr


def test_clean_after_tests_passes(tmp_path):
    repo = _repo(tmp_path, "mkdir -p ignored && touch ignored/x")
    r = _run(repo)
    assert r.returncode == 0, r.stderr
    assert "clean after make test" in r.stdout


def test_failing_tests_fail_the_run(tmp_path):
    repo = _repo(tmp_path, "false")
    assert _run(repo).returncode != 0
