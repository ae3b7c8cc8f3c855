"""The public API: every documented name is exported from ``otas_logs``, lazily (``import
otas_logs`` and the light names import no model library), and each is its defining module's own."""

from __future__ import annotations

import importlib
import subprocess
import sys

import otas_logs
from tests.test_cli import HEAVY


def test_every_exported_name_is_its_modules_own():
    for name in otas_logs.__all__:
        if name == "__version__":
            continue
        module = importlib.import_module(otas_logs._EXPORTS[name])
        assert getattr(otas_logs, name) is getattr(module, name), name
        assert name in module.__all__, f"{module.__name__}.__all__ misses {name}"


def test_import_and_light_names_import_no_model_library(sample_bag):
    code = (
        "import sys, otas_logs\n"
        f"otas_logs.inspect_log({str(sample_bag)!r}); otas_logs.load_preset('small'); otas_logs.LogInput\n"
        "print(sorted(m for m in sys.modules if m.split('.')[0] in " + repr(HEAVY) + "))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["[]"]


def test_unknown_names_are_attribute_errors():
    try:
        otas_logs.no_such_name  # noqa: B018
    except AttributeError as err:
        assert "no_such_name" in str(err)
    else:
        raise AssertionError("no AttributeError")


def test_all_lists_exactly_the_exports():
    assert sorted(otas_logs.__all__) == sorted(["__version__", *otas_logs._EXPORTS])


# each subpackage's public names: its own modules', exported lazily where they load torch
SUBPACKAGES = ("bench", "config", "eval", "frames", "geometry", "jobs", "models", "ros", "sources", "writers")


def test_every_subpackage_exports_its_modules_own_names():
    for package in SUBPACKAGES:
        module = importlib.import_module(f"otas_logs.{package}")
        assert module.__all__, package
        for name in module.__all__:
            value = getattr(module, name)
            defining = importlib.import_module(getattr(value, "__module__", module.__name__))
            assert getattr(defining, name) is value, f"otas_logs.{package}.{name}"
            assert name in defining.__all__, f"{defining.__name__}.__all__ misses {name}"


def test_the_top_level_holds_no_benchmark_formatter_or_backend():
    """What a user of the README's commands needs; the rest is its subpackage's."""
    moved = {"format_bench", "run_model_bench", "format_summary", "in_process", "ray_tasks", "log_protocol"}
    assert not moved & set(otas_logs.__all__)
    assert not [n for n in otas_logs.__all__ if n.startswith("format_")]
    assert otas_logs.bench.run_reader_bench.__module__ == "otas_logs.bench.reader_bench"
    assert otas_logs.jobs.ray_tasks.__module__ == "otas_logs.jobs.label_backends"


def test_subpackages_that_load_torch_export_lazily():
    code = (
        "import sys, otas_logs.bench, otas_logs.eval, otas_logs.jobs, otas_logs.models\n"
        "print(sorted(m for m in sys.modules if m.split('.')[0] in " + repr(HEAVY) + "))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["[]"]
