"""Who may import whom (ARCHITECTURE.md, docs/architecture.md), checked on the source.

* The scene contract (``service/scene``) imports nothing else of ours: the API, the CLI
  and the worker all stand on it.
* The control plane (``service``) never imports the worker or pyopencl, so an API machine
  needs no OpenCL; only the CLI may import the worker, lazily, inside the commands that
  render in process or run a worker.
* The worker never imports the API or the CLI (it reaches storage over HTTP).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent


def _imports(path: Path) -> list[tuple[str, bool]]:
    """(absolute module name, at module level?) of every import in a file."""
    rel = path.relative_to(REPO).with_suffix("")
    package = list(rel.parts[:-1]) if rel.name != "__init__" else list(rel.parts[:-1])
    tree = ast.parse(path.read_text(), filename=str(path))
    top = {id(node) for node in tree.body}
    # Imports under `if TYPE_CHECKING:` at module level count as module level too.
    for node in tree.body:
        if isinstance(node, ast.If):
            top |= {id(n) for n in ast.walk(node)}
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(a.name, id(node) in top) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - node.level + 1]
                name = ".".join(base + ([node.module] if node.module else []))
            else:
                name = node.module or ""
            out.append((name, id(node) in top))
    return out


def _files(folder: str) -> list[Path]:
    return sorted(p for p in (REPO / folder).rglob("*.py") if "__pycache__" not in p.parts)


def _ours(name: str) -> bool:
    return name.split(".")[0] in ("service", "worker", "kernels", "bench", "tests")


@pytest.mark.parametrize("path", _files("service/scene"), ids=lambda p: str(p.relative_to(REPO)))
def test_the_scene_contract_imports_nothing_else_of_ours(path):
    bad = [n for n, _ in _imports(path) if _ours(n) and not n.startswith("service.scene")]
    assert not bad, f"{path.relative_to(REPO)} imports {bad}: the contract must stand alone"


@pytest.mark.parametrize("path", _files("service"), ids=lambda p: str(p.relative_to(REPO)))
def test_the_control_plane_never_imports_the_worker_or_opencl(path):
    lazy_ok = path == REPO / "service" / "cli.py"
    bad = [n for n, module_level in _imports(path) if (n.split(".")[0] in ("worker", "pyopencl")) and (module_level or not lazy_ok)]
    assert not bad, f"{path.relative_to(REPO)} imports {bad}"


@pytest.mark.parametrize("path", _files("worker"), ids=lambda p: str(p.relative_to(REPO)))
def test_the_worker_never_imports_the_api_or_the_cli(path):
    bad = [n for n, _ in _imports(path) if n.startswith(("service.api", "service.cli", "service.storage", "service.localfarm"))]
    assert not bad, f"{path.relative_to(REPO)} imports {bad}"


def test_the_checker_sees_a_back_edge(tmp_path):
    """The rule above fails on a contract module that imports the API (the test can fail)."""
    fake = REPO / "service" / "scene" / "_layering_probe.py"
    fake.write_text("from ..api import app\n")
    try:
        names = [n for n, _ in _imports(fake)]
    finally:
        fake.unlink()
    assert "service.api" in names
