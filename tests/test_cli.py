"""The command line: help, exit codes, one-line errors, fast start-up without model libraries."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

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


def _wait_for(predicate, process: subprocess.Popen, seconds: float = 120.0) -> None:
    deadline = time.monotonic() + seconds
    while not predicate():
        assert process.poll() is None, f"ended early: {process.communicate()}"
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.05)


def _partials(folder: Path) -> list[str]:
    return [p.name for p in folder.iterdir() if ".partial-" in p.name]


@pytest.mark.parametrize(("signum", "code"), [(signal.SIGTERM, 143), (signal.SIGHUP, 129)])
def test_termination_signals_end_like_ctrl_c(tmp_path, signum, code):
    out = tmp_path / "long.mcap"  # far more frames than the test waits for (minutes of writing)
    # not 100000: the sample plans every frame's TF before its first write (12 s at 100000)
    args = ["sample", str(out), "--frames", "3000", "--size", "320x240"]
    process = subprocess.Popen(
        [sys.executable, "-m", "otas_logs", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    _wait_for(lambda: _partials(tmp_path), process)
    process.send_signal(signum)
    _, err = process.communicate(timeout=60)
    assert process.returncode == code
    assert err.splitlines()[-1] == f"error: terminated by {signal.Signals(signum).name}"
    assert err.count("error:") == 1
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    "args",
    [
        ["frames", "{bag}", "--slop-ms", "nan"],
        ["frames", "{bag}", "--start", "nan"],
        ["frames", "{bag}", "--end", "inf"],
        ["frames", "{bag}", "--tf-tolerance-ms", "nan"],
        ["frames", "{bag}", "--max-depth-m", "-inf"],
        ["frames", "{bag}", "--min-translation-m", "nan"],
        ["sample", "{tmp}/s.mcap", "--rate-hz", "nan"],
        ["map", "{bag}", "-o", "{tmp}/m.mcap", "--voxel-m", "nan"],
        ["label", "{bag}", "-o", "{tmp}/ds", "--classes", "c.toml", "--every-s", "nan"],
    ],
)
def test_non_finite_numbers_are_refused_naming_the_option(sample_bag, tmp_path, capsys, args):
    argv = [a.format(bag=sample_bag, tmp=tmp_path) for a in args]
    assert main(argv) == 2
    option, value = argv[-2:]
    message = f"Invalid value for '{option}': '{value}' is not a finite number"
    assert capsys.readouterr().err == f"error: {message}\n"
    assert list(tmp_path.iterdir()) == []


def _one_error(capsys) -> str:
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: "), err
    return err.strip()


def test_no_output_may_replace_an_input_or_another_output(sample_bag, tmp_path, capsys):
    log = tmp_path / "run.mcap"
    log.write_bytes(sample_bag.read_bytes())
    image = tmp_path / "frame.png"
    image.write_bytes(b"not checked: refused before reading")
    classes = tmp_path / "classes.toml"
    classes.write_text('[[class]]\nname = "road"\nprompts = ["road"]\n')
    before = {p: p.read_bytes() for p in (log, image, classes)}
    eval_args = ["eval", str(log), "--format", "log", "--weights", "random", "--device", "cpu"]
    over_log = f"error: {log}: output would overwrite the dataset"
    cases = [
        ([*eval_args, "--report", str(log)], over_log),
        ([*eval_args, "--json", str(log), "--overwrite"], over_log),
        ([*eval_args, "--report", str(tmp_path / "r"), "--json", str(tmp_path / "r")], "must name different"),
        (
            ["features", str(image), "-o", str(image), "--overwrite"],
            f"error: {image}: output would overwrite the input image",
        ),
        (
            ["annotate", str(log), "-o", str(classes), "--classes", str(classes), "--overwrite"],
            f"error: {classes}: output would overwrite the preset or classes file",
        ),
        (
            ["map", str(log), "-o", str(tmp_path / "m.mcap"), "--rrd", str(tmp_path / "m.mcap")],
            "must name different files",
        ),
        (
            ["label", str(log), "-o", str(log), "--classes", str(classes)],
            f"error: -o {log}: is the input {log}; the dataset needs a folder of its own",
        ),
        (
            ["label", str(log), "-o", str(tmp_path), "--classes", str(classes), "--overwrite"],
            f"error: {log}: an input inside the dataset folder {tmp_path} (-o must name another)",
        ),
    ]
    for args, message in cases:
        assert main(args) == 2, args
        assert message in _one_error(capsys), args
    assert {p: p.read_bytes() for p in before} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["classes.toml", "frame.png", "run.mcap"]


def test_a_hard_link_to_the_input_is_the_input(sample_bag, tmp_path, capsys):
    log = tmp_path / "run.mcap"
    log.write_bytes(sample_bag.read_bytes())
    os.link(log, tmp_path / "alias.mcap")
    args = ["annotate", str(log), "-o", str(tmp_path / "alias.mcap"), "--overwrite", "--weights", "random"]
    assert main(args) == 2
    assert _one_error(capsys) == f"error: {tmp_path / 'alias.mcap'}: output would overwrite the input log"


@pytest.mark.parametrize("target", ["out.mcap", "sub/out.mcap"])
def test_an_unwritable_output_folder_is_one_line(tmp_path, target):
    folder = Path(tempfile.mkdtemp())  # not under tmp_path: another user must reach it
    out = folder / target
    # root writes anywhere: it becomes nobody, once a first run has imported what the command needs
    code = (
        "import os, sys\n"
        "from otas_logs.cli import main\n"
        f"assert main(['sample', {str(tmp_path / 'warm.mcap')!r}, '--frames', '2', '--size', '64x48']) == 0\n"
        "if os.geteuid() == 0:\n"
        "    os.setgid(65534)\n"
        "    os.setuid(65534)\n"
        f"sys.exit(main(['sample', {str(out)!r}, '--frames', '2', '--size', '64x48']))\n"
    )
    try:
        folder.chmod(0o555)
        result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
        assert result.returncode == 1
        where = "" if target == "out.mcap" else f" ({folder / 'sub'})"
        assert result.stderr == f"error: {out}: cannot be written: Permission denied{where}\n"
        assert list(folder.iterdir()) == []
    finally:
        folder.chmod(0o755)
        shutil.rmtree(folder)


def test_a_file_size_limit_is_one_line_and_leaves_no_temporary(tmp_path):
    out = tmp_path / "big.mcap"
    code = (
        "import resource, sys\n"
        "resource.setrlimit(resource.RLIMIT_FSIZE, (64 * 1024, 64 * 1024))\n"
        "from otas_logs.cli import main\n"
        f"sys.exit(main(['sample', {str(out)!r}, '--frames', '50', '--size', '160x120']))\n"
    )
    # SIGXFSZ keeps its default action here (a core dump): main() must ignore it to see EFBIG
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert result.returncode == 1
    assert result.stderr == (
        f"error: {out}: cannot be written: File too large: the file-size limit (ulimit -f) was reached\n"
    )
    assert list(tmp_path.iterdir()) == []


def test_error_messages_escape_control_characters(tmp_path, capsys):
    path = tmp_path / "evil\x1b]0;pwned\x07\nname.mcap"
    path.write_text("junk")
    assert main(["info", str(path)]) == 1
    err = capsys.readouterr().err
    assert "\x1b" not in err and "\x07" not in err and err.count("\n") == 1
    assert "evil\\x1b]0;pwned\\x07\\x0aname.mcap: not an MCAP file" in err


def test_an_unexpected_file_error_names_the_file_and_handlers_are_restored(sample_bag, monkeypatch, capsys):
    from otas_logs.sources import inspect

    def refuse(_log):
        raise PermissionError(13, "Permission denied", "/data/run.mcap")

    monkeypatch.setattr(inspect, "inspect_log", refuse)
    before = {s: signal.getsignal(s) for s in (signal.SIGTERM, signal.SIGHUP, signal.SIGXFSZ)}
    assert main(["info", str(sample_bag)]) == 1
    assert capsys.readouterr().err == "error: /data/run.mcap: Permission denied\n"
    assert {s: signal.getsignal(s) for s in before} == before
