"""The wheel carries what an installed otas-logs needs: every subpackage, the presets, the message
definitions, py.typed and the console script (CI also installs it and runs it from elsewhere)."""

from __future__ import annotations

import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
import tomllib

ROOT = Path(__file__).resolve().parents[1]


def test_every_subpackage_is_listed_for_the_wheel():
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    found = {"otas_logs"} | {f"otas_logs.{p.parent.name}" for p in (ROOT / "otas_logs").glob("*/__init__.py")}
    assert set(config["packages"]) == found | {"otas_logs.pipelines", "otas_logs.schemas"}
    assert config["package-dir"] == {"otas_logs.pipelines": "pipelines", "otas_logs.schemas": "schemas"}


@pytest.mark.slow
def test_the_wheel_ships_presets_and_message_definitions(tmp_path):
    build = subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "--no-build-isolation",
            "-q",
            str(ROOT),
            "-w",
            str(tmp_path),
        ],
        capture_output=True,
        text=True,
        check=False,
    )
    assert build.returncode == 0, build.stderr
    (wheel,) = tmp_path.glob("otas_logs-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    presets = {p.name for p in (ROOT / "pipelines").glob("*.toml")}
    assert {f"otas_logs/pipelines/{p}" for p in presets} <= names and "small.toml" in presets
    for msg in (ROOT / "schemas").glob("*/msg/*.msg"):
        assert f"otas_logs/schemas/{msg.relative_to(ROOT / 'schemas')}" in names
    assert "otas_logs/py.typed" in names and "otas_logs/stages/kmeans.py" in names
    assert "otas_logs/sinks/foxglove_layout.json" in names  # annotate --foxglove-layout's template
    for page in (ROOT / "otas_logs" / "tune" / "static").iterdir():  # the tune page, no external assets
        assert f"otas_logs/tune/static/{page.name}" in names
    entry_points = next(n for n in names if n.endswith("entry_points.txt"))
    assert "otas-logs = otas_logs.cli:main" in zipfile.ZipFile(wheel).read(entry_points).decode()


def test_presets_and_definitions_are_read_as_package_resources():
    from otas_logs.config import load_preset, preset_names
    from otas_logs.ros.typestore import message_definitions

    assert {"small", "spatial", "rellis"} <= set(preset_names())
    assert load_preset("small").name == "small"
    assert set(message_definitions()) == {"otas_msgs/msg/TokenClusters", "otas_msgs/msg/VoxelMap"}


def test_the_version_is_the_distributions():
    from importlib.metadata import version

    import otas_logs

    assert otas_logs.__version__ == version("otas-logs")
    with pytest.raises(AttributeError):
        otas_logs.nothing_here  # noqa: B018
