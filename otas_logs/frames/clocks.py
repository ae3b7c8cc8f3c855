"""Which clock frames are synchronised on, and saying times and clock trouble in words.

A message has two times: its header stamp (the driver's clock, when the data was captured) and
its log time (the recorder's clock, when it was written). Frames are synchronised on header
stamps, which are exact, unless they are unusable: a driver that stamps every image alike, or
0. ``--clock log`` then uses every message's log time instead (images, depth, camera infos,
TF and poses alike); ``auto`` (the default) decides from the colour topic's first stamps, and
says so. ``--start``/``--end`` always select on log time, which every log has and ``info`` shows.
"""

from __future__ import annotations

import datetime as dt
import itertools

from otas_logs.errors import UsageError

__all__ = ["CLOCKS", "check_clock", "choose_clock", "clocks_apart", "when"]

CLOCKS = ("auto", "header", "log")
_SECOND = 1_000_000_000
_APART_NS = 3600 * _SECOND  # further apart than any latency: two clocks, not one


def when(stamp_ns: int) -> str:
    """A time in words: a date for stamps after 2000, else seconds (a simulation clock, or a
    robot that booted without time sync)."""
    if stamp_ns >= 946_684_800 * _SECOND:
        moment = dt.datetime.fromtimestamp(stamp_ns // _SECOND, tz=dt.timezone.utc)
        return f"{moment:%Y-%m-%d %H:%M:%S}.{stamp_ns % _SECOND // 1_000_000:03d} UTC"
    return f"{stamp_ns / _SECOND:.3f} s"


def check_clock(option: str) -> None:
    if option not in CLOCKS:
        raise UsageError(f"`clock` {option!r}: expected one of {', '.join(CLOCKS)}")


def choose_clock(option: str, topic: str, stamps_ns: tuple[int, ...]) -> tuple[str, str | None]:
    """``header`` or ``log``, and a warning when ``auto`` chose log time, from the colour topic's
    first header stamps (``stamps_ns``, in log order)."""
    check_clock(option)
    if option != "auto":
        return option, None
    if len(stamps_ns) < 2:
        return "header", None
    if not any(stamps_ns):
        why = f"the header stamps of the first {len(stamps_ns)} images on {topic} are all 0"
    elif any(b <= a for a, b in itertools.pairwise(stamps_ns)):
        repeats = len(stamps_ns) - len(set(stamps_ns))
        why = f"{topic}'s header stamps do not advance ({repeats} of its first {len(stamps_ns)} repeat"
        why += " an earlier one)" if repeats else "; they go back)"
    else:
        return "header", None
    return "log", f"{why}: frames are synchronised on log time (`clock='header'` keeps the stamps)"


def clocks_apart(what: str, stamp_ns: int, other: str, first_ns: int, last_ns: int) -> str | None:
    """A sentence when ``stamp_ns`` lies hours outside ``first_ns..last_ns``: the two come from
    different clocks (a TF publisher without time sync, images stamped by another machine)."""
    gap = first_ns - stamp_ns if stamp_ns < first_ns else stamp_ns - last_ns
    if gap < _APART_NS:
        return None
    return (
        f"{what} at {when(stamp_ns)}, but {other} from {when(first_ns)} to {when(last_ns)}: "
        f"{gap / _SECOND / 3600:.1f} h apart, so the two are on different clocks; "
        "`clock='log'` synchronises on log time"
    )
