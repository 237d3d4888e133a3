"""OpenCL C sources of the renderer, one file per concern, shipped as package data.

`source("integrators/path.cl")` returns a self-contained program text: every
``#include "x/y.cl"`` is expanded here, once per file, relative to this
folder. Expanding includes ourselves (instead of passing ``-I`` to the
compiler) keeps PoCL's binary cache keyed on the full text, so an edited
header can never leave a stale binary in ``POCL_CACHE_DIR``.

Every program starts with the device layout (`kernels.layout.opencl_prelude`):
the records, codes and argument lists declared once in Python, which the host
packs and binds by.
"""

from __future__ import annotations

import re
from functools import cache
from pathlib import Path

from .layout import opencl_prelude

ROOT = Path(__file__).resolve().parent
_INCLUDE = re.compile(r'^\s*#\s*include\s+"([^"]+)"\s*$', re.M)


class KernelSourceError(RuntimeError):
    pass


def _expand(path: Path, seen: set[Path], stack: tuple[Path, ...]) -> str:
    if path in stack:
        raise KernelSourceError(f"include cycle: {' -> '.join(p.name for p in stack + (path,))}")
    if path in seen:
        return ""
    seen.add(path)
    if not path.is_file():
        raise KernelSourceError(f"kernel source not found: {path.relative_to(ROOT) if path.is_relative_to(ROOT) else path}")
    text = path.read_text()

    def include(m: re.Match) -> str:
        target = (ROOT / m.group(1)).resolve()
        return _expand(target, seen, stack + (path,))

    rel = path.relative_to(ROOT) if path.is_relative_to(ROOT) else path
    return f"// ---- {rel} ----\n" + _INCLUDE.sub(include, text) + "\n"


@cache
def _source(name: str) -> str:
    return _expand((ROOT / name).resolve(), set(), ())


def source(name: str, prelude: str = "") -> str:
    """The program text of ``name`` with includes expanded, after the device layout and ``prelude``."""
    return opencl_prelude() + prelude + _source(name)


def source_from_text(text: str, prelude: str = "") -> str:
    """Expand the includes of a program given as text (test kernels use this), after the
    device layout and ``prelude``."""
    seen: set[Path] = set()

    def include(m: re.Match) -> str:
        return _expand((ROOT / m.group(1)).resolve(), seen, ())

    return opencl_prelude() + prelude + _INCLUDE.sub(include, text)
