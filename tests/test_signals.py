"""``annotate`` given SIGTERM anywhere in its life exits promptly: 143, one error line, neither its
outputs (the MCAP and the recording) nor their temporaries left; and no run, signalled or
finished, leaves anything in the temporary directory (each used to leave an empty
``torchinductor_<user>`` folder there)."""

from __future__ import annotations

import os
import pty
import re
import signal
import subprocess
import sys
import termios
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from otas_logs.cli.app import Terminated, _describe, _termination_behind
from otas_logs.sample import SampleOptions, write_sample_bag
from tests.jobs._mcap import RANDOM, decoded

EXIT_WITHIN_S = 30.0
CONCURRENT_RUNS = 3  # a busy machine, as when the hang was seen, within the memory of a small one
# Small encoder inputs and grid: the runs check a process's life, not its masks; two batches of two
# frames, so that the resize threads run.
FAST = [
    *RANDOM,
    "--prompt",
    "road",
    "--batch-size",
    "2",
    "--set",
    "alignment.grid_size=8",
    "--set",
    "encoders.vision_size_px=112",
    "--set",
    "encoders.language_short_side_px=112",
]


@dataclass
class _Run:
    """One ``annotate`` process in its own folder: its outputs in out/, its TMPDIR in tmp/."""

    folder: Path
    trigger: Callable[[_Run], bool] | None  # when to send SIGTERM; None: never
    started: float = 0.0
    lines: list[tuple[float, str]] = field(default_factory=list)  # stderr, with the time seen
    frames_done: int = 0  # as the progress bar shows it
    partials_seen: int = 0  # outputs being written at once, at most
    returncode: int | None = None
    signalled_after_s: float | None = None
    exit_after_signal_s: float | None = None

    @property
    def out(self) -> Path:
        return self.folder / "out"

    @property
    def tmp(self) -> Path:
        return self.folder / "tmp"

    def seconds(self) -> float:
        return time.monotonic() - self.started

    def line_seen(self, prefix: str, then_s: float = 0.0) -> bool:
        return any(line.startswith(prefix) and time.monotonic() >= t + then_s for t, line in self.lines)


# Start-up (perhaps before the CLI's handler is installed), the run resolved, model building
# (imports, torch._dynamo among them, and weights), the run starting (reader, writer, the first
# batch and the first resize threads: where the hang was), the last batch. The progress bar
# (stderr is a terminal) shows frames done at most every 0.1 s.
SIGNAL_POINTS: dict[str, Callable[[_Run], bool]] = {
    "interpreter start-up": lambda run: run.seconds() >= 0.3,
    "run resolved": lambda run: run.line_seen("warning: --weights random"),
    "building the models": lambda run: run.line_seen("models: ", then_s=1.5),
    "run starting": lambda run: run.partials_seen == 2,  # both outputs being written
    "last batch": lambda run: run.frames_done >= 1,
}
_FRAMES_DONE = re.compile(r"annotate: (\d+)/\d+ frames")


def _drive(run: _Run, log: Path) -> None:
    run.out.mkdir(parents=True)
    run.tmp.mkdir()
    env = {**os.environ, "TMPDIR": str(run.tmp), "OMP_NUM_THREADS": "2", "PYTHONUNBUFFERED": "1"}
    env.pop("TORCHINDUCTOR_CACHE_DIR", None)
    outputs = ["-o", str(run.out / "a.mcap"), "--rrd", str(run.out / "a.rrd")]
    command = [sys.executable, "-m", "otas_logs", "annotate", str(log), *outputs, *FAST]
    terminal, stderr = pty.openpty()  # a terminal, so that the progress bar shows
    termios.tcsetwinsize(stderr, (24, 100))
    run.started = time.monotonic()
    process = subprocess.Popen(
        command, cwd=run.folder, env=env, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=stderr
    )
    os.close(stderr)

    def read() -> None:
        pending = ""
        while True:
            try:
                chunk = os.read(terminal, 4096)
            except OSError:  # EIO: the process has closed its end
                chunk = b""
            if not chunk:
                break
            pending += chunk.decode(errors="replace")
            run.frames_done = max([run.frames_done, *map(int, _FRAMES_DONE.findall(pending))])
            *complete, pending = re.split(r"[\r\n]", pending)  # the bar redraws after a \r
            run.lines.extend((time.monotonic(), part) for part in complete if part.strip())
        if pending.strip():
            run.lines.append((time.monotonic(), pending))
        os.close(terminal)

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    signalled = 0.0
    try:
        while process.poll() is None:
            partials = sum(".partial-" in p.name for p in run.out.iterdir())
            run.partials_seen = max(run.partials_seen, partials)
            now = time.monotonic()
            if not signalled and run.trigger is not None and run.trigger(run):
                process.send_signal(signal.SIGTERM)
                signalled, run.signalled_after_s = now, now - run.started
            elif signalled and now - signalled > EXIT_WITHIN_S:
                return  # hung: returncode stays None
            elif now - run.started > 300:
                return
            time.sleep(0.02)
        run.returncode = process.returncode
        if signalled:
            run.exit_after_signal_s = time.monotonic() - signalled
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
        reader.join(timeout=5)


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, _Run]:
    """Every signal point's run and one left to finish, a few at a time, from one four-frame log."""
    root = tmp_path_factory.mktemp("signals")
    log = root / "four.mcap"
    write_sample_bag(log, SampleOptions(frames=4, width=160, height=120, seed=5))
    points: dict[str, Callable[[_Run], bool] | None] = {"finished": None, **SIGNAL_POINTS}
    runs = {name: _Run(root / f"run{i}", trigger) for i, (name, trigger) in enumerate(points.items())}
    slots = threading.Semaphore(CONCURRENT_RUNS)

    def drive(run: _Run) -> None:
        with slots:
            _drive(run, log)

    drivers = [threading.Thread(target=drive, args=(run,)) for run in runs.values()]
    for driver in drivers:
        driver.start()
    for driver in drivers:
        driver.join()
    return runs


def _report(run: _Run) -> str:
    lines = "\n".join(f"  {t - run.started:6.2f} s  {line[:100]}" for t, line in run.lines)
    return (
        f"exit code {run.returncode}, signalled after {run.signalled_after_s} s, exited "
        f"{run.exit_after_signal_s} s later; stderr:\n{lines}"
    )


@pytest.mark.slow
@pytest.mark.parametrize("point", list(SIGNAL_POINTS))
def test_sigterm_anywhere_in_a_run_ends_it_promptly_and_leaves_nothing(runs, point):
    run = runs[point]
    assert run.returncode is not None, f"no exit within {EXIT_WITHIN_S} s of SIGTERM: {_report(run)}"
    errors = [line for _, line in run.lines if line.startswith("error:")]
    outputs = sorted(p.name for p in run.out.iterdir())
    if run.returncode == 0:  # finished before its signal point came
        assert outputs == ["a.mcap", "a.rrd"] and errors == [], _report(run)
    elif run.returncode == -signal.SIGTERM:  # before the CLI took the signal over: nothing begun
        assert point == "interpreter start-up" and errors == [] and outputs == [], _report(run)
    else:
        assert run.returncode == 143, _report(run)
        assert errors == ["error: terminated by SIGTERM"] == [run.lines[-1][1]], _report(run)
        assert not any("Traceback" in line for _, line in run.lines), _report(run)
        if outputs and point == "last batch":  # the signal came as the complete outputs were renamed
            assert set(outputs) <= {"a.mcap", "a.rrd"}, _report(run)
            if "a.mcap" in outputs:  # each one whole or not there
                assert len(decoded(run.out / "a.mcap", ["/otas/tokens"])) == 4
        else:
            assert outputs == [], _report(run)
    assert list(run.tmp.iterdir()) == [], _report(run)


@pytest.mark.slow
def test_a_finished_run_leaves_the_temporary_directory_as_it_was(runs):
    run = runs["finished"]
    assert run.returncode == 0, _report(run)
    assert sorted(p.name for p in run.out.iterdir()) == ["a.mcap", "a.rrd"]
    assert list(run.tmp.iterdir()) == [], _report(run)  # no torchinductor_<user> folder


def test_an_error_raised_while_the_signal_unwinds_still_ends_the_run_as_terminated():
    """The signal's exception landing in threading's locking as a thread starts turns into
    ``RuntimeError: release unlocked lock``: still exit 143, "terminated by SIGTERM"."""
    terminated = Terminated(signal.SIGTERM)
    try:
        try:
            raise terminated
        except Terminated:
            raise RuntimeError("release unlocked lock") from None
    except RuntimeError as err:
        replaced = err
    assert _termination_behind(replaced) is terminated
    assert _describe(_termination_behind(replaced)) == (143, "terminated by SIGTERM")
    other = ValueError("not a signal")
    assert _termination_behind(other) is other


_IMPORTS = """
import os
from otas_logs.models.runtime import import_torch_dynamo

import_torch_dynamo()
import torchvision  # which timm, open_clip and sam2 import

print(os.environ.get("TORCHINDUCTOR_CACHE_DIR"))
"""


def test_the_model_libraries_import_without_making_torchs_cache_folder(tmp_path):
    """torch._dynamo's import (through torchvision) made $TMPDIR/torchinductor_<user>; torch's
    variable for the folder is left unset afterwards, so a later torch.compile has its default."""
    env = {k: v for k, v in os.environ.items() if k != "TORCHINDUCTOR_CACHE_DIR"}
    result = subprocess.run(
        [sys.executable, "-c", _IMPORTS],
        env={**env, "TMPDIR": str(tmp_path)},
        check=False,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 0 and result.stdout == "None\n", result.stderr
    assert list(tmp_path.iterdir()) == []
