"""Text from logs and file names made safe to print: control characters shown, never obeyed.

Topic names, attachment names and paths come from files anyone can write; an escape sequence in
one would otherwise move the cursor, retitle the window or hide text when printed.
"""

from __future__ import annotations

import re

__all__ = ["printable"]

# C0 and C1 controls, DEL, and the bidirectional overrides that reorder what a terminal shows
_CONTROL = re.compile("[\x00-\x1f\x7f-\x9f\u202a-\u202e\u2066-\u2069]")


def printable(text: object) -> str:
    """``str(text)`` with each control character written as its escape, e.g. ``\\x1b``."""
    return _CONTROL.sub(_escape, str(text))


def _escape(match: re.Match[str]) -> str:
    code = ord(match.group())
    return f"\\x{code:02x}" if code < 0x100 else f"\\u{code:04x}"
