"""What `clfarm`'s start-up imports (each command's, before it runs): the settings and the scene's
limits, not the scene models (service/scene/__init__.py)."""

from __future__ import annotations

import importlib
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent


def test_the_cli_does_not_import_the_scene_models():
    """`import service.cli` (every command's start-up) loads the settings and the scene's limits only:
    the scene models with numpy (~0.13 s) and rich's progress bars (~15 ms) come with the commands that use them."""
    unwanted = ("numpy", "service.scene.scene", "service.scene.shapes", "rich.progress")
    code = f"import sys, service.cli; print(sorted(m for m in {unwanted!r} if m in sys.modules))"
    r = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, env={"PYTHONPATH": str(REPO)})
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[]"


def test_the_scene_packages_names_load_with_their_modules():
    import service.scene as package
    from service.scene import scene as scene_module
    from service.scene import shapes

    assert package.Scene is scene_module.Scene and package.validate_scene is scene_module.validate_scene
    assert package.Mesh is shapes.Mesh
    assert sorted(package.__all__) == sorted(package._HOMES)  # (every name has its module, and only those)
    for name in package.__all__:
        assert getattr(importlib.import_module(f"service.scene.{package._HOMES[name]}"), name) is getattr(package, name)
    with pytest.raises(AttributeError, match="no attribute 'Nope'"):
        package.Nope  # noqa: B018
