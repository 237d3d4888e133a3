"""README's test command is `scripts/test`, and it works on a fresh machine (issue 9, item 19).

On a fresh machine chromium is missing and `python -m pytest` failed at collection; the
script installs it with apt-get first. `.ci/run` runs exactly the README's command.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys

from farm_fixtures import REPO


def readme_test_command() -> str:
    setup = REPO.joinpath("README.md").read_text().split("## Set-up", 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"```bash\n(.*?)\n```", setup, re.S)
    assert len(blocks) == 2, "the set-up is two commands"
    return blocks[1].strip()


def test_ci_runs_the_readmes_test_command_after_installing_from_nothing_and_linting():
    command = readme_test_command()
    assert command.split()[0] == "scripts/test"
    ci = [line.strip() for line in REPO.joinpath(".ci/run").read_text().splitlines() if line.strip() and not line.startswith("#")]
    assert ci[-1] == command, "the last thing CI runs is the README's test command"
    for step in ("python3 -m venv .venv", "python -m pip install -e '.[test]'", "ruff check .", "ruff format --check ."):
        assert step in ci and ci.index(step) < len(ci) - 1, step
    assert any(line.startswith("export POCL_CACHE_DIR=") for line in ci)
    assert os.access(REPO / "scripts" / "test", os.X_OK) and os.access(REPO / ".ci" / "run", os.X_OK)


def fake_bin(tmp_path, log):
    """apt-get and sudo that record how they were called (installing packages is what cannot run in a test)."""
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    for name in ("apt-get", "sudo"):
        tool = bin_dir / name
        body = 'echo "$(basename "$0") $*" >> ' + str(log) + ('\nexec "$@"' if name == "sudo" else "")
        tool.write_text("#!/bin/sh\n" + body + "\n")
        tool.chmod(0o755)
    return bin_dir


def test_a_missing_chromium_is_installed_with_apt_get_before_the_tests(tmp_path):
    log = tmp_path / "calls"
    env = {**os.environ, "PATH": f"{fake_bin(tmp_path, log)}:{os.environ['PATH']}", "CHROMIUM": str(tmp_path / "no-chromium")}
    r = subprocess.run([REPO / "scripts" / "test", "--version"], env=env, capture_output=True, text=True, timeout=120)
    calls = log.read_text().splitlines()
    assert [c for c in calls if c.startswith("apt-get")] == ["apt-get update -q", "apt-get install -y -q chromium"], calls
    assert (os.getuid() == 0) == (not any(c.startswith("sudo") for c in calls)), "sudo only when not root"
    assert r.returncode != 0 and "there is none at" in r.stderr, "the fake install installs nothing: the script says so and stops"


def test_with_chromium_present_it_runs_pytest_with_the_arguments_given(tmp_path):
    log = tmp_path / "calls"
    present = tmp_path / "chromium"
    present.write_text("#!/bin/sh\n")
    present.chmod(0o755)
    env = {**os.environ, "PATH": f"{fake_bin(tmp_path, log)}:{os.environ['PATH']}", "CHROMIUM": str(present), "PYTHON": sys.executable}
    argv = [REPO / "scripts" / "test", "-q", "--collect-only", "tests/test_setup_script.py"]
    r = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "test_with_chromium_present_it_runs_pytest_with_the_arguments_given" in r.stdout
    assert not log.exists(), "nothing installed"
