"""The library speaks in fields, the CLI in flags (issue 29, section 3)."""

from __future__ import annotations

import io
import re
import tokenize
from pathlib import Path

import pytest

from otas_logs.cli.flags import FIELD_FLAGS, as_flags, exit_code
from otas_logs.errors import InputLogError, OutputExistsError, UsageError

PACKAGE = Path(__file__).resolve().parents[1] / "otas_logs"
FLAG = re.compile(r"(?<![\w-])--[a-z][a-z0-9-]*")
MARK = re.compile(r"`([a-z][a-z0-9_.]*)(?:=[^`]*)?`")
# bench cameras runs the command line itself: its argv holds flags, no message does
ARGV_MODULES = {"bench/cameras_bench.py"}
# settings the library names that no flag sets (the Python API's own)
NO_FLAG = {"max_pending", "wait_s", "queue_size"}


def _message_strings(path: Path) -> list[tuple[int, str]]:
    """The string literals of a module that are not docstrings."""
    tokens = list(tokenize.generate_tokens(io.StringIO(path.read_text()).readline))
    out, previous = [], None
    for i, tok in enumerate(tokens):
        if tok.type == tokenize.STRING:
            starts_line = previous is None or previous.type in (
                tokenize.NEWLINE,
                tokenize.INDENT,
                tokenize.DEDENT,
            )
            alone = i + 1 < len(tokens) and tokens[i + 1].type == tokenize.NEWLINE
            if not (starts_line and alone):
                out.append((tok.start[0], tok.string))
        if tok.type not in (tokenize.COMMENT, tokenize.NL):
            previous = tok
    return out


def _library_modules() -> list[Path]:
    return sorted(p for p in PACKAGE.rglob("*.py") if p.relative_to(PACKAGE).parts[0] != "cli")


def test_no_library_message_names_a_flag():
    found = [
        f"{path.relative_to(PACKAGE)}:{line}: {text[:80]}"
        for path in _library_modules()
        if str(path.relative_to(PACKAGE)) not in ARGV_MODULES
        for line, text in _message_strings(path)
        if FLAG.search(text)
    ]
    assert not found, "\n".join(found)


def test_every_setting_a_message_names_is_a_flag_or_an_api_setting():
    """A misspelt field would reach the command line as a name no flag sets."""
    named = {
        mark
        for path in _library_modules()
        for _, text in _message_strings(path)
        for mark in MARK.findall(text)
        if "_" in mark or "." in mark or mark in FIELD_FLAGS
    }
    assert named, "the library names no settings: the scan is broken"
    assert named - set(FIELD_FLAGS) <= NO_FLAG, sorted(named - set(FIELD_FLAGS) - NO_FLAG)


@pytest.mark.parametrize(
    ("message", "shown"),
    [
        ("`stride` 0: must be at least 1", "--stride 0: must be at least 1"),
        ("read every one with `camera='all'`", "read every one with --camera all"),
        ("or read without poses (`with_pose=False`)", "or read without poses (--no-pose)"),
        ("`rgb_topic` '/cam/image' is not in the log", "--rgb '/cam/image' is not in the log"),
        ("`start_s` and `end_s` are log time", "--start and --end are log time"),
        ("use larger voxels (`spatial.voxel_size_m`)", "use larger voxels (--voxel-m)"),
        # not a setting, or one no flag sets: as it was
        ("run `otas-logs map` first", "run `otas-logs map` first"),
        ("`max_pending` 0: must be at least 1", "`max_pending` 0: must be at least 1"),
    ],
)
def test_the_cli_shows_settings_as_flags(message, shown):
    assert as_flags(message) == shown


def test_a_marked_value_is_shown_as_typed_on_the_command_line():
    assert as_flags("`camera='/zed/zed_node'`") == "--camera /zed/zed_node"
    assert as_flags("`stride`") == "--stride"


def test_exit_codes_are_the_clis():
    assert exit_code(UsageError("x")) == 2
    assert exit_code(OutputExistsError("x")) == 2  # a UsageError
    assert exit_code(InputLogError("x")) == 1


def test_a_library_error_names_the_field_and_the_cli_its_flag(tmp_path, capsys):
    from otas_logs.cli import main
    from otas_logs.frames.options import ReaderOptions

    with pytest.raises(UsageError, match=r"^`stride` 0: must be at least 1$"):
        ReaderOptions(stride=0)
    log = tmp_path / "drive.mcap"
    log.write_bytes(b"\x89MCAP0\r\n")
    assert main(["frames", str(log), "--stride", "0"]) == 2
    assert capsys.readouterr().err.strip().endswith("error: --stride 0: must be at least 1")


STORED = re.compile(r"otas_msgs/msg/|otas_provenance|/otas/map/|/tokens\b")


def test_only_the_formats_package_spells_the_stored_formats():
    """The annotated log and the voxel map are written and read in formats/ only: elsewhere their
    types, topics and records are the formats' names, never their own strings."""
    found = [
        f"{path.relative_to(PACKAGE)}:{line}: {text[:80]}"
        for path in _library_modules()
        if path.relative_to(PACKAGE).parts[0] != "formats"
        for line, text in _message_strings(path)
        if STORED.search(text)
    ]
    assert not found, "\n".join(found)
