"""The layering of docs/architecture.md, the public API, and the tutorial's code."""

from __future__ import annotations

import importlib
import pkgutil
import re
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
DOCS = REPO / "docs"


def _loaded_after(statement: str) -> set[str]:
    code = f"import sys; {statement}; print(' '.join(sorted(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    return set(out.stdout.split())


@pytest.mark.parametrize(
    "statement",
    [
        "import planners, planners.world, planners.faf, planners.astar_controller, planners.oracle, planners.scenarios",
        "import donuts_core, donuts_core.sweep, donuts_core.fileio, donuts_core.progress",
        "import donuts_mj",
        "import donuts_mj.magnets.law, donuts_mj.magnets.bank, donuts_mj.execution.settings",
        "from donuts_mj.cli.main import main",
    ],
)
def test_the_mujoco_free_layers_load_no_mujoco(statement):
    assert "mujoco" not in _loaded_after(statement)


def test_every_public_name_resolves():
    import donuts_mj

    assert donuts_mj.__version__
    for name in donuts_mj.__all__:
        assert getattr(donuts_mj, name) is not None, name
    with pytest.raises(AttributeError):
        donuts_mj.no_such_thing  # noqa: B018


def test_the_docs_use_only_the_public_api():
    """``dm.NAME`` and ``from donuts_mj import NAME`` in the docs are exported by donuts_mj."""
    import donuts_mj

    used = set()
    for page in DOCS.glob("*.md"):
        text = page.read_text()
        used |= set(re.findall(r"\bdm\.([A-Za-z_]\w*)", text))
        for names in re.findall(r"from donuts_mj import ([\w, ]+)", text):
            used |= {n.strip() for n in names.split(",")}
    assert used, "the docs use no public name: the test would check nothing"
    missing = sorted(n for n in used if n not in donuts_mj.__all__)
    assert not missing, f"used in docs/ but not exported by donuts_mj: {missing}"


def test_every_subpackage_says_what_it_holds():
    for root in ("donuts_core", "donuts_mj", "planners"):
        pkg = importlib.import_module(root)
        assert (pkg.__doc__ or "").strip(), root
        for info in pkgutil.walk_packages(pkg.__path__, prefix=f"{root}."):
            if info.ispkg and not info.name.endswith(".models"):
                assert (importlib.import_module(info.name).__doc__ or "").strip(), info.name


def test_architecture_page_names_every_subpackage():
    page = (DOCS / "architecture.md").read_text()
    for path in sorted((REPO / "donuts_mj").iterdir()):
        if path.is_dir() and (path / "__init__.py").exists():
            assert f"donuts_mj/{path.name}/" in page, path.name


def test_the_tutorial_runs(tmp_path, monkeypatch, capsys):
    text = (DOCS / "tutorial.md").read_text()
    code = "\n".join(re.findall(r"```python\n(.*?)```", text, re.S))
    assert 20 <= len(code.splitlines()) <= 40
    monkeypatch.chdir(tmp_path)
    exec(compile(code, str(DOCS / "tutorial.md"), "exec"), {"__name__": "tutorial"})
    out = capsys.readouterr().out
    assert "table carries" in out and "(0, 0, 1, 6)" in out
