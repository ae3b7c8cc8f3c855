"""Seeded fuzzing of the sample log: byte flips and truncations through ``info``, ``frames`` and
``annotate``. Whatever the damage: exit 0, 1 or 2; at most one ``error:`` line and never an
internal error; no output under its final name after a failure, no temporary left; bounded memory.
"""

from __future__ import annotations

import random
import resource
from pathlib import Path

import pytest

from otas_logs.cli import main
from otas_logs.sample import SampleOptions, write_sample_bag
from tests.jobs._mcap import RANDOM

SEED = 20261216
FLIPS, TRUNCATIONS, ANNOTATED = 300, 80, 3
PEAK_GROWTH_MB = 600  # the process's peak RSS may grow this much over the whole campaign


@pytest.fixture(scope="module", params=["raw", "jpeg"])
def pristine(request, tmp_path_factory) -> bytes:
    """A 4-frame 64x48 sample log: raw rgb8 colour, or JPEG CompressedImage colour."""
    path = tmp_path_factory.mktemp("fuzz") / "pristine.mcap"
    options = SampleOptions(frames=4, width=64, height=48, seed=3, compressed=request.param == "jpeg")
    write_sample_bag(path, options)
    return path.read_bytes()


def _damaged(data: bytes, rng: random.Random) -> list[tuple[str, bytes]]:
    cases = []
    for i in range(FLIPS):
        at = rng.randrange(len(data))
        flipped = bytearray(data)
        flipped[at] ^= rng.randrange(1, 256)
        cases.append((f"flip{i}@{at}", bytes(flipped)))
    for i in range(TRUNCATIONS):
        cut = rng.randrange(1, len(data))
        cases.append((f"cut{i}@{cut}", data[:cut]))
    return cases


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def _check(argv: list[str], name: str, capsys: pytest.CaptureFixture[str]) -> int:
    code = main(argv)
    err = capsys.readouterr().err
    errors = [line for line in err.splitlines() if line.startswith("error:")]
    assert code in (0, 1, 2), (name, argv[0], code, err)
    assert "internal error" not in err and "Traceback" not in err, (name, argv[0], err)
    assert len(errors) <= 1 and (code == 0) == (not errors), (name, argv[0], code, err)
    return code


def _leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if ".partial" in p.name)


def test_damaged_logs_through_info_and_frames(pristine, tmp_path, capsys):
    rng = random.Random(SEED)
    log = tmp_path / "damaged.mcap"
    before = _peak_rss_mb()
    outcomes = {0: 0, 1: 0, 2: 0}
    for name, data in _damaged(pristine, rng):
        log.write_bytes(data)
        for command in (["info", str(log)], ["frames", str(log), "--jsonl"]):
            outcomes[_check(command, name, capsys)] += 1
    assert _leftovers(tmp_path) == []
    assert _peak_rss_mb() - before < PEAK_GROWTH_MB
    assert outcomes[0] and outcomes[1]  # the campaign reaches both the readers' success and failure


def test_damaged_logs_through_annotate_leave_no_partial_output(pristine, tmp_path, capsys):
    rng = random.Random(SEED + 1)
    cases = _damaged(pristine, rng)
    picked = rng.sample(cases, ANNOTATED)
    for name, data in picked:
        folder = tmp_path / name
        folder.mkdir()
        log, out, rrd = folder / "in.mcap", folder / "out.mcap", folder / "out.rrd"
        log.write_bytes(data)
        argv = ["annotate", str(log), "-o", str(out), "--rrd", str(rrd), *RANDOM, "--prompt", "road"]
        code = _check([*argv, "--set", "alignment.grid_size=8"], name, capsys)
        assert _leftovers(folder) == []
        if code != 0:
            assert not out.exists() and not rrd.exists(), name
        assert log.read_bytes() == data  # the input is never touched
