"""The commands shown in the README and docs/ run as written."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest

from otas_logs.cli import cli, main

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
CLASSES_TOML = (
    'negatives = ["sky"]\n[[class]]\nname = "road"\nprompts = ["gravel road", "dirt road"]\n'
    '[[class]]\nname = "tree"\nprompts = ["tree"]\n'
)


def _console_commands(path: Path) -> list[str]:
    blocks = re.findall(r"```console\n(.*?)```", path.read_text(), re.DOTALL)
    return [line[2:] for block in blocks for line in block.splitlines() if line.startswith("$ ")]


def _write_frame_png(path: Path) -> None:
    import cv2

    from otas_logs.sample import SampleOptions
    from otas_logs.sample.bag import SampleRig

    rig = SampleRig.build(SampleOptions(frames=2, width=160, height=120, seed=1))
    cv2.imwrite(str(path), rig.render(rig.color_stamp_ns(0), with_color=True).rgb[:, :, ::-1])


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: p.name)
def test_documented_commands_run(doc, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    _write_frame_png(tmp_path / "frame.png")  # the image the `features` examples read
    (tmp_path / "classes.toml").write_text(CLASSES_TOML)  # the classes the `label` examples use
    for command in _console_commands(doc):
        argv = shlex.split(command)
        assert argv[0] == "otas-logs", f"{doc.name}: only otas-logs commands belong in console blocks"
        assert main(argv[1:]) == 0, f"{doc.name}: {command!r} failed: {capsys.readouterr().err}"


def _python_blocks(path: Path) -> list[str]:
    return re.findall(r"```python\n(.*?)```", path.read_text(), re.DOTALL)


@pytest.mark.parametrize("doc", [d for d in DOCS if _python_blocks(d)], ids=lambda p: p.name)
def test_documented_python_runs(doc, tmp_path, monkeypatch, request):
    """Each ```python block runs as written, in order, in one folder (later blocks use earlier files)."""
    monkeypatch.chdir(tmp_path)
    if "ray_tasks(" in doc.read_text():
        request.getfixturevalue("local_ray")  # the session's Ray instance, not one started here
    for i, block in enumerate(_python_blocks(doc)):
        exec(compile(block, f"{doc.name}[python block {i}]", "exec"), {"__name__": "__docs__"})


def test_readme_lists_every_command():
    readme = (ROOT / "README.md").read_text()
    for name in cli.commands:
        assert f"otas-logs {name}" in readme, f"README does not document {name!r}"


def test_architecture_names_every_module():
    text = (ROOT / "docs" / "architecture.md").read_text()
    for module in sorted((ROOT / "otas_logs").rglob("*.py")):
        if module.name == "__init__.py":
            continue
        rel = module.relative_to(ROOT / "otas_logs")
        name = rel.name if len(rel.parts) == 1 else rel.as_posix().split("/", 1)[1]
        assert f"`{name}`" in text or f"`otas_logs/{rel.as_posix()}`" in text, f"architecture.md misses {rel}"


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def test_every_name_imported_across_modules_is_in_its_modules_all():
    """A name another module of the package imports is part of its module's interface: in __all__."""
    import ast

    trees = {_module_name(p): ast.parse(p.read_text()) for p in (ROOT / "otas_logs").rglob("*.py")}
    exported: dict[str, set[str]] = {}
    for name, tree in trees.items():
        for node in tree.body:
            targets = node.targets if isinstance(node, ast.Assign) else []
            if any(isinstance(t, ast.Name) and t.id == "__all__" for t in targets):
                exported[name] = {e.value for e in node.value.elts}  # type: ignore[attr-defined]
    missing = []
    for name, tree in trees.items():
        for node in ast.walk(tree):
            if not (isinstance(node, ast.ImportFrom) and node.level == 0 and node.module in trees):
                continue
            for alias in node.names:
                submodule = f"{node.module}.{alias.name}" in trees
                if not submodule and alias.name not in exported.get(node.module, set()):
                    missing.append(f"{node.module}.{alias.name} (imported by {name})")
    assert not missing, "not in __all__: " + ", ".join(sorted(set(missing)))


def test_the_parity_numbers_come_from_the_reference_check_itself():
    """docs/parity.md quotes no measured table by hand: the reference check writes its tables,
    commits and exit status into docs/reference-check.md, which parity.md links."""
    parity = (ROOT / "docs" / "parity.md").read_text()
    measured = (ROOT / "docs" / "reference-check.md").read_text()
    assert "[reference-check.md](reference-check.md)" in parity
    assert "| DINO tokens" not in parity and "| voxels (reference / ours)" not in parity
    assert "Written by `tools/reference_check/run.sh` (do not edit)" in measured
    assert "Exit status" in measured and "| image |" in measured
