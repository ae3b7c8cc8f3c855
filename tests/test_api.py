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
