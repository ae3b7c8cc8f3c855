"""``make test`` does the set-up its tests need: the browser tests' chromium is installed with
apt-get when it is missing and we are root, else make stops at once with one line saying what to
install (before: six errors deep in the browser tests on a fresh machine)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.skipif(shutil.which("make") is None, reason="make is not installed")


def _browser(**variables: str) -> subprocess.CompletedProcess[str]:
    args = [f"{k}={v}" for k, v in variables.items()]
    return subprocess.run(
        ["make", "-s", "-C", str(ROOT), "browser", *args],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )


def test_a_present_chromium_is_left_alone():
    done = _browser(CHROMIUM=sys.executable)  # any command that exists
    assert done.returncode == 0 and done.stdout == "" and done.stderr == ""


@pytest.mark.skipif(os.geteuid() != 0, reason="the install path is taken as root only")
def test_a_missing_chromium_is_installed_with_apt_get(tmp_path):
    log = tmp_path / "calls"
    stand_in = tmp_path / "apt-get"
    stand_in.write_text(f'#!/bin/sh\necho "$@" >> {log}\n')
    stand_in.chmod(0o755)
    done = _browser(CHROMIUM=str(tmp_path / "no-chromium"), APT_GET=str(stand_in))
    assert done.returncode == 0, done.stderr
    assert log.read_text().splitlines() == ["update -qq", "install -y -qq chromium"]
    assert "installing chromium for the tune page's browser tests" in done.stdout


def test_without_chromium_or_a_way_to_install_it_make_stops_in_one_line(tmp_path):
    done = _browser(CHROMIUM=str(tmp_path / "no-chromium"), APT_GET=str(tmp_path / "no-apt-get"))
    assert done.returncode != 0
    ours = [line for line in done.stderr.splitlines() if not line.startswith(("make:", "make["))]
    assert ours == [
        "make test: the tune page's browser tests need chromium: apt-get install chromium (as root)"
    ]
