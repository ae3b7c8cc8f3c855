"""The built-in sample recording: a rendered outdoor drive with ground truth."""

from __future__ import annotations

from otas_logs.sample.bag import SampleOptions as SampleOptions
from otas_logs.sample.bag import SampleReport as SampleReport
from otas_logs.sample.bag import SampleRig as SampleRig
from otas_logs.sample.bag import write_sample_bag as write_sample_bag

__all__ = ["SampleOptions", "SampleReport", "SampleRig", "write_sample_bag"]
