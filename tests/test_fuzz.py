"""Seeded fuzzing of the sample log: byte flips and truncations through ``info``, ``frames`` and
``annotate``. Whatever the damage: exit 0, 1 or 2; at most one ``error:`` line and never an
internal error; no output under its final name after a failure, no temporary left; bounded memory.

The base log's bytes are the same on every CPU (the sample's maths avoids CPU-dependent kernels,
checked below), so a seeded campaign is the same campaign everywhere; every case names the base's
digest, which also changes with the mcap or OpenCV version.
"""

from __future__ import annotations

import hashlib
import os
import random
import resource
import subprocess
import sys
from pathlib import Path

import pytest

from otas_logs.cli import main
from otas_logs.sample import SampleOptions, write_sample_bag
from tests.jobs._mcap import RANDOM

SEED = 20261216
FLIPS, TRUNCATIONS, ANNOTATED = 300, 80, 3
PEAK_GROWTH_MB = 600  # the process's peak RSS may grow this much over the whole campaign


# numpy's AVX-512 loops (names of numpy 2 and of numpy 1) and OpenBLAS's AVX2 kernels: what an
# AVX2-only machine (an AMD EPYC) computes with
AVX2_ONLY = {
    "NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR AVX512F AVX512CD AVX512_SKX AVX512_CLX "
    "AVX512_CNL",
    "OPENBLAS_CORETYPE": "Haswell",
}
WRITE_BASES = """
import hashlib, sys
from pathlib import Path
from otas_logs.sample import SampleOptions, write_sample_bag
for kind in ("raw", "jpeg"):
    path = Path(sys.argv[1]) / f"{kind}.mcap"
    write_sample_bag(path, SampleOptions(frames=4, width=64, height=48, seed=3, compressed=kind == "jpeg"))
    print(hashlib.sha256(path.read_bytes()).hexdigest())
"""


def _write_bases(folder: Path, env: dict[str, str]) -> list[str]:
    done = subprocess.run(
        [sys.executable, "-c", WRITE_BASES, str(folder)],
        env={**os.environ, **env},
        capture_output=True,
        text=True,
        timeout=300,
        check=True,
    )
    return done.stdout.split()


@pytest.fixture(scope="module", params=["raw", "jpeg"])
def pristine(request, tmp_path_factory) -> bytes:
    """A 4-frame 64x48 sample log: raw rgb8 colour, or JPEG CompressedImage colour."""
    path = tmp_path_factory.mktemp("fuzz") / "pristine.mcap"
    options = SampleOptions(frames=4, width=64, height=48, seed=3, compressed=request.param == "jpeg")
    write_sample_bag(path, options)
    return path.read_bytes()


def test_the_campaign_base_is_the_same_without_avx512(tmp_path):
    # it differed in /odom (BLAS products, numpy's AVX-512 arctan): flip231@37833 of the JPEG
    # campaign found a bug on an AMD machine that this machine's campaign never tried
    (tmp_path / "native").mkdir()
    (tmp_path / "avx2").mkdir()
    native = _write_bases(tmp_path / "native", {})
    assert _write_bases(tmp_path / "avx2", AVX2_ONLY) == native


def _damaged(data: bytes, rng: random.Random) -> list[tuple[str, bytes]]:
    base = hashlib.sha256(data).hexdigest()[:16]  # a case is the same case only on the same base
    cases = []
    for i in range(FLIPS):
        at = rng.randrange(len(data))
        flipped = bytearray(data)
        flipped[at] ^= rng.randrange(1, 256)
        cases.append((f"flip{i}@{at} of base {base}", bytes(flipped)))
    for i in range(TRUNCATIONS):
        cut = rng.randrange(1, len(data))
        cases.append((f"cut{i}@{cut} of base {base}", data[:cut]))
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
        folder = tmp_path / name.split()[0]
        folder.mkdir()
        log, out, rrd = folder / "in.mcap", folder / "out.mcap", folder / "out.rrd"
        log.write_bytes(data)
        argv = ["annotate", str(log), "-o", str(out), "--rrd", str(rrd), *RANDOM, "--prompt", "road"]
        code = _check([*argv, "--set", "alignment.grid_size=8"], name, capsys)
        assert _leftovers(folder) == []
        if code != 0:
            assert not out.exists() and not rrd.exists(), name
        assert log.read_bytes() == data  # the input is never touched


# Our own outputs read back are inputs too: seeded mutations of the stored records themselves
# (the tokens message, the provenance record, the voxel map), through the commands that read them
# back (prompt, query), with the same invariants as above.
STORED = 24  # cases per stored format: half of them the record's message, half its provenance
COUNTS = (0, 1, 2, 7, 8, 9, 24, 255, 256, 4096, 2**16, 2**31, 2**32 - 1)  # uint32 fields
SIZES_M = (0.0, -0.5, float("nan"), float("inf"), 1e-30, 1e30)  # float32 scalars
JSON_VALUES = ("null", "[]", "{}", '"x"', "1e999", str(2**70), "-1", "[" * 3000 + "]" * 3000, '{"rgb": 5}')
# (topic, type, uint32 fields, float32 scalars, arrays and their dtypes) of each stored message
RECORDS = {
    "tokens": (
        "/otas/tokens",
        "otas_msgs/msg/TokenClusters",
        ("image_width", "image_height", "grid_size", "clusters", "embed_dim"),
        (),
        {"labels": "u1", "pooled": "f4"},
    ),
    "map": (
        "/otas/map/voxels",
        "otas_msgs/msg/VoxelMap",
        ("voxels", "embed_dim"),
        ("voxel_size_m",),
        {"centers": "f4", "features": "f4", "colors": "u1", "counts": "u4"},
    ),
}


def _message_mutation(rng: random.Random, record: str) -> tuple[str, object]:
    import numpy as np

    from tests._stored import edit_fields, replace_bytes

    topic, kind, counts, scalars, arrays = RECORDS[record]
    choice = rng.randrange(4)
    if choice == 0:  # a field set to an extreme
        name = rng.choice(counts + scalars)
        value = rng.choice(SIZES_M if name in scalars else COUNTS)
        return f"{name}={value}", edit_fields(topic, kind, **{name: value})
    if choice == 1:  # an array of another length or other values
        name = rng.choice(sorted(arrays))
        length = rng.choice([0, 1, 63, 64, 65, 512, 24 * 512])
        value = rng.choice([0.0, 250.0, float("nan"), float("inf")] if arrays[name] == "f4" else [0, 7, 250])
        return f"{name}[{length}]={value}", edit_fields(
            topic, kind, **{name: np.full(length, value, arrays[name])}
        )
    if choice == 2:  # a flipped byte of the CDR
        at, bits = rng.randrange(4, 200), rng.randrange(1, 256)
        return f"flip@{at}", replace_bytes(topic, lambda d: d[:at] + bytes([d[at] ^ bits]) + d[at + 1 :])
    cut = rng.randrange(0, 300)
    return f"cut@{cut}", replace_bytes(topic, lambda d: d[:cut])


def _stored_cases(rng: random.Random, record: str, keys: list[str]) -> list[tuple[str, dict]]:
    from tests._stored import edit_provenance

    cases = []
    for _ in range(STORED // 2):
        name, edit = _message_mutation(rng, record)
        cases.append((name, {"messages": edit}))
    for _ in range(STORED - STORED // 2):
        key, value = rng.choice(keys), rng.choice(JSON_VALUES)
        cases.append((f"provenance {key}={value[:12]}", {"metadata": edit_provenance(**{key: value})}))
    return cases


@pytest.mark.parametrize("record", sorted(RECORDS))
def test_damaged_stored_records_through_prompt_and_query(stored, tmp_path, capsys, record):
    from tests._stored import rewrite_mcap
    from tests.jobs._mcap import metadata

    source = stored[0] if record == "tokens" else stored[1]
    command = "prompt" if record == "tokens" else "query"
    keys = sorted(metadata(source)["otas_provenance"])
    rng = random.Random(f"{SEED}-{record}")
    outcomes = {0: 0, 1: 0, 2: 0}
    for i, (name, edit) in enumerate(_stored_cases(rng, record, keys)):
        folder = tmp_path / str(i)
        folder.mkdir()
        damaged, out = folder / "in.mcap", folder / "out.mcap"
        rewrite_mcap(source, damaged, **edit)
        code = _check([command, str(damaged), "-o", str(out), *RANDOM, "--prompt", "road"], name, capsys)
        outcomes[code] += 1
        assert _leftovers(folder) == [] and (code == 0 or not out.exists()), name
    assert outcomes[0] and outcomes[1]  # the campaign reaches both the readers' success and failure
