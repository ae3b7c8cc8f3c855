"""Shared fixtures: small sample bags written once per test session into a temporary folder."""

from __future__ import annotations

from pathlib import Path

import pytest

from otas_logs.sample import SampleOptions, write_sample_bag

SMALL = SampleOptions(frames=12, width=160, height=120, seed=3)


@pytest.fixture(scope="session")
def sample_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 12-frame raw rgb8 sample recording at 160x120."""
    path = tmp_path_factory.mktemp("sample") / "sample.mcap"
    write_sample_bag(path, SMALL)
    return path


@pytest.fixture(scope="session")
def sample_bag_compressed(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The same recording with JPEG CompressedImage colour frames."""
    path = tmp_path_factory.mktemp("sample") / "sample_jpeg.mcap"
    write_sample_bag(path, SampleOptions(**{**SMALL.__dict__, "compressed": True}))
    return path
