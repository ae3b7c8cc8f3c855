"""The public face is documented: every exported function and class has a Google-style docstring
(Args / Returns / Raises, as rosbags), checked here and by ruff's pydocstyle rules (issue 29, 5)."""

from __future__ import annotations

import ast
import importlib
import inspect
import subprocess
import sys
from functools import cache
from pathlib import Path

import pytest

import otas_logs

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = (
    "",
    "bench",
    "config",
    "eval",
    "frames",
    "geometry",
    "jobs",
    "models",
    "ros",
    "sources",
    "storage",
    "writers",
)
# ruff's pydocstyle rules for the sections that are there (google convention, pyproject.toml)
RUFF_RULES = "D410,D411,D412,D414,D416,D417"


@cache
def _public() -> dict[str, object]:
    """Every exported name (``otas_logs.X`` and the subpackages' own) and its object."""
    out: dict[str, object] = {}
    for package in PACKAGES:
        module = importlib.import_module(f"otas_logs.{package}" if package else "otas_logs")
        for name in module.__all__:
            if name == "__version__":
                continue
            value = getattr(module, name)
            if inspect.isfunction(value) or inspect.isclass(value):
                out[f"{value.__module__}.{value.__qualname__}"] = value
    return out


def _node(value: object) -> ast.FunctionDef | ast.ClassDef:
    source = Path(inspect.getfile(inspect.unwrap(value))).read_text()  # type: ignore[arg-type]
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, (ast.FunctionDef, ast.ClassDef)) and node.name == value.__name__:  # type: ignore[attr-defined]
            return node
    raise AssertionError(f"no definition of {value}")


def _problems(value: object) -> list[str]:
    node = _node(value)
    doc = ast.get_docstring(node) or ""
    if not doc:
        return ["no docstring"]
    if isinstance(node, ast.ClassDef):
        return []
    out = []
    params = [a.arg for a in (*node.args.posonlyargs, *node.args.args, *node.args.kwonlyargs)]
    params = [p for p in params if p not in ("self", "cls")]
    if params and "Args:" not in doc:
        out.append(f"no Args: section for {', '.join(params)}")
    returns = node.returns is not None and ast.unparse(node.returns) not in ("None", "NoReturn")
    if returns and "Returns:" not in doc and "Yields:" not in doc:
        out.append("no Returns: section")
    raises = any(isinstance(n, ast.Raise) and n.exc is not None for n in ast.walk(node))
    if raises and "Raises:" not in doc:
        out.append("raises, but has no Raises: section")
    return out


def test_the_public_names_are_found():
    found = _public()
    assert "otas_logs.frames.reader.FrameReader" in found and "otas_logs.jobs.annotate.annotate" in found
    assert len(found) > 60


@pytest.mark.parametrize("qualified", sorted(_public()))
def test_every_exported_function_and_class_has_a_google_docstring(qualified):
    assert not _problems(_public()[qualified]), f"{qualified}: {'; '.join(_problems(_public()[qualified]))}"


def test_ruff_pydocstyle_passes_on_the_public_modules():
    files = sorted({inspect.getfile(inspect.unwrap(v)) for v in _public().values()})  # type: ignore[arg-type]
    ruff = Path(sys.executable).with_name("ruff")
    out = subprocess.run(
        [str(ruff), "check", "--select", RUFF_RULES, "--no-cache", *files],
        capture_output=True,
        text=True,
        cwd=ROOT,
        check=False,
    )
    assert out.returncode == 0, out.stdout[-4000:]


def test_the_top_level_is_the_public_api():
    assert set(otas_logs.__all__) - {"__version__"} <= set(otas_logs._EXPORTS)
