"""Robot clocks: simulation time, no time sync, stamps that repeat or jump, TF on another clock.

Each log is an OAK-D layout written with rosbags; only its header stamps and log times differ.
``--start``/``--end`` select on log time; frames synchronise on header stamps unless ``--clock
log`` (or ``auto``, when the stamps repeat) says to use log times.
"""

from __future__ import annotations

import pytest

from otas_logs.errors import InputLogError, UsageError
from otas_logs.frames import FrameReader, ReaderOptions
from otas_logs.frames.clocks import choose_clock, when
from tests._drivers import START_NS, write_driver_log

PERIOD = 100_000_000  # 10 Hz
WALL = START_NS  # the recorder's clock


def _log(tmp_path, frames=20, **clocks):
    return write_driver_log(tmp_path / "oak", "oakd", frames=frames, ros1=False, **clocks)


@pytest.mark.parametrize("robot_start_ns", [0, 5 * 10**9, 100 * 10**9], ids=["sim-0", "sim-5s", "boot-1970"])
def test_start_and_end_select_on_log_time_whatever_the_stamps(tmp_path, robot_start_ns):
    """Stamps from a simulation (from 0) or a robot without time sync (1970), logged in 2026."""
    log = _log(
        tmp_path,
        camera_ns=lambda i: robot_start_ns + i * PERIOD,
        tf_ns=lambda i: robot_start_ns + i * PERIOD,
        log_ns=lambda i: WALL + i * PERIOD,
    )
    everything = list(FrameReader(log))
    assert len(everything) == 20
    frames = list(FrameReader(log, ReaderOptions(start_s=0.5, end_s=1.25)))
    # the log starts at the static TF (log_ns(-1)): 0.5 s after it is sample 4's log time + latency
    logged = [f.stamp_ns for f in everything if WALL + 0.4e9 <= f.rgb_log_time_ns < WALL + 1.15e9]
    assert [f.stamp_ns for f in frames] == logged and len(logged) == 8
    absolute = list(
        FrameReader(log, ReaderOptions(start_s=(WALL + 0.4e9) / 1e9, end_s=(WALL + 1.15e9) / 1e9))
    )
    assert [f.stamp_ns for f in absolute] == logged


def test_a_range_that_selects_nothing_says_when_the_images_were_logged(tmp_path):
    log = _log(tmp_path, camera_ns=lambda i: i * PERIOD, tf_ns=lambda i: i * PERIOD)
    with pytest.raises(InputLogError) as caught:
        list(FrameReader(log, ReaderOptions(start_s=30, end_s=40)))
    message = str(caught.value)
    assert (
        "no colour image on '/oak/rgb/image_raw' in the range `start_s` 30 (2025-12-17 19:33:49.900 UTC)"
        in message
    )
    assert "the log runs from 2025-12-17 19:33:19.900 UTC to 2025-12-17 19:33:22" in message
    assert "`start_s` and `end_s` are log time" in message


def test_stamps_that_never_advance_are_synchronised_on_log_time(tmp_path):
    """A driver that stamps every image alike: auto mode reads every frame, on log time, and says so."""
    log = _log(tmp_path, camera_ns=lambda i: START_NS)
    reader = FrameReader(log)
    frames = list(reader)
    assert reader.topics.clock == "log" and len(frames) == 20
    assert all(0 < f.depth_stamp_ns - f.stamp_ns < 1_000_000 for f in frames)  # log times, a latency apart
    assert any("header stamps do not advance" in w and "log time" in w for w in reader.report.warnings)
    header = FrameReader(log, ReaderOptions(clock="header"))
    assert len(list(header)) == 1
    assert header.report.skipped["repeated colour stamp"] == 19  # the true reason, not "no depth"


def test_a_clock_that_jumps_back_says_so_and_log_time_reads_through_it(tmp_path):
    def stamps(i):
        return START_NS + i * PERIOD - (6 * 10**9 if i >= 10 else 0)

    log = _log(tmp_path, camera_ns=stamps, tf_ns=stamps)
    reader = FrameReader(log)
    frames = list(reader)
    assert reader.topics.clock == "header" and len(frames) == 10
    assert reader.report.skipped["colour stamp went back"] == 10
    log_frames = list(FrameReader(log, ReaderOptions(clock="log")))
    assert len(log_frames) == 20


def test_only_frames_after_a_jump_is_an_error_naming_the_jump(tmp_path):
    def stamps(i):
        return START_NS + i * PERIOD - (6 * 10**9 if i >= 10 else 0)

    log = _log(tmp_path, camera_ns=stamps, tf_ns=stamps)
    with pytest.raises(
        InputLogError,
        match=r"went back 5\.800 s \(to .*\) at log time .*: the camera's clock jumped; `clock='log'`",
    ):
        list(FrameReader(log, ReaderOptions(start_s=1.15)))  # only frames after the jump


def test_tf_on_another_clock_says_the_clocks_disagree_in_dates(tmp_path):
    log = _log(tmp_path, tf_ns=lambda i: 12 * 10**9 + i * PERIOD)  # TF from a publisher in 1970
    with pytest.raises(InputLogError) as caught:
        list(FrameReader(log))
    message = str(caught.value)
    assert "the colour images on '/oak/rgb/image_raw' are stamped at 2025-12-17 19:33:20.000 UTC" in message
    assert "the TF are stamped from 11.900 s to 14.000 s" in message
    assert "different clocks; `clock='log'`" in message and "1766000000" not in message
    assert len(list(FrameReader(log, ReaderOptions(clock="log")))) == 20


def test_choose_clock_and_when():
    assert choose_clock("auto", "/c", (1, 2, 3)) == ("header", None)
    assert choose_clock("auto", "/c", (5,)) == ("header", None)
    clock, note = choose_clock("auto", "/c", (0, 0, 0))
    assert clock == "log" and "all 0" in note
    assert choose_clock("auto", "/c", (3, 2, 4))[0] == "log"
    assert choose_clock("header", "/c", (0, 0)) == ("header", None)
    with pytest.raises(UsageError, match="`clock` 'wall'"):
        choose_clock("wall", "/c", ())
    with pytest.raises(UsageError, match="`clock` 'wall'"):
        ReaderOptions(clock="wall")
    assert when(12_345_000_000) == "12.345 s"
    assert when(START_NS) == "2025-12-17 19:33:20.000 UTC"
