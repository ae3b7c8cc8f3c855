"""An annotated sample log shared by the job tests (annotating costs seconds)."""

from __future__ import annotations

import pytest

from otas_logs.cli import main
from tests.jobs._mcap import RANDOM


@pytest.fixture(scope="package")
def annotated(sample_bag, tmp_path_factory):
    out_dir = tmp_path_factory.mktemp("annotate")
    out, rrd = out_dir / "run.otas.mcap", out_dir / "run.rrd"
    args = ["annotate", str(sample_bag), "-o", str(out), "--rrd", str(rrd), *RANDOM]
    assert main([*args, "--prompt", "gravel road", "--negative", "sky", "--batch-size", "5"]) == 0
    return out, rrd
