"""The command line: help, exit codes, one-line errors, fast start-up without model libraries."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from otas_logs import __version__
from otas_logs.cli import main

HEAVY = ("torch", "timm", "open_clip", "sam2", "cv2", "rerun")


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "otas_logs", *args], capture_output=True, text=True, check=False
    )


def test_help_and_version():
    result = _run("--help")
    assert result.returncode == 0
    for command in ("info", "sample"):
        assert command in result.stdout
    assert _run("--version").stdout.strip() == f"otas-logs, version {__version__}"
    assert _run().returncode == 0  # no arguments: the help


@pytest.mark.parametrize("args", [["--help"], ["info", "{bag}"], ["info", "{bag}", "--json"]])
def test_light_commands_do_not_import_model_libraries(sample_bag, args):
    argv = [a.format(bag=sample_bag) for a in args]
    code = (
        "import sys, io, contextlib\n"
        "from otas_logs.cli import main\n"
        "with contextlib.redirect_stdout(io.StringIO()):\n"
        f"    rc = main({argv!r})\n"
        "print(rc, sorted(m for m in sys.modules if m.split('.')[0] in " + repr(HEAVY) + "))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout.split()
    assert out == ["0", "[]"]


def test_usage_errors_exit_2_with_one_line(tmp_path, capsys):
    assert main(["sample", str(tmp_path / "x.mcap"), "--size", "big"]) == 2
    assert capsys.readouterr().err == "error: --size 'big': expected WIDTHxHEIGHT, e.g. 640x480\n"
    assert main(["sample", str(tmp_path / "x.mcap"), "--frames", "0"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "--frames" in err and err.count("\n") == 1
    assert main(["no-such-command"]) == 2
    assert capsys.readouterr().err.startswith("error: No such command")
    assert not (tmp_path / "x.mcap").exists()


def test_debug_shows_the_traceback(tmp_path):
    path = tmp_path / "bad.mcap"
    path.write_text("junk")
    plain = _run("info", str(path))
    assert plain.returncode == 1 and "Traceback" not in plain.stderr
    assert plain.stderr.strip().splitlines() == [
        f"error: {path}: not an MCAP file or ROS bag (unrecognised first bytes b'junk')"
    ]
    debug = _run("--debug", "info", str(path))
    assert debug.returncode == 1 and "Traceback" in debug.stderr and "InputLogError" in debug.stderr


def test_sample_writes_and_refuses_to_overwrite(tmp_path, capsys):
    out = tmp_path / "s.mcap"
    args = ["sample", str(out), "--frames", "2", "--size", "64x48", "--seed", "5", "--rate-hz", "5"]
    assert main(args) == 0
    assert "wrote" in capsys.readouterr().out
    assert main(["info", str(out), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    counts = {t["topic"]: t["count"] for t in report["topics"]}
    assert counts["/camera/color/image_raw"] == 2
    before = out.read_bytes()
    assert main(args) == 2
    assert "output exists" in capsys.readouterr().err
    assert out.read_bytes() == before
    assert main([*args, "--overwrite", "--compressed"]) == 0
    capsys.readouterr()
    assert main(["info", str(out), "--json"]) == 0
    topics = {t["topic"] for t in json.loads(capsys.readouterr().out)["topics"]}
    assert "/camera/color/image_raw/compressed" in topics
    assert [p.name for p in tmp_path.iterdir()] == ["s.mcap"]
