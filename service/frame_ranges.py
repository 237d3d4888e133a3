"""Frame ranges and frame-numbered file names: ``--frames 1-120x2`` and ``out/shot.####.exr``.

A range is ``A``, ``A-B`` or ``A-BxS``: frames A, A + S, ... up to B, inclusive,
in the scene's frame numbers (negative numbers are written ``-5--1``). It sets
the scene's ``animation`` block (start, end, step) before submitting, so the
farm renders exactly those frames; the range must lie inside the scene's own
``animation`` range (`apply_range`), since the scene's tracks are only checked
there.

A pattern names one file per frame: each run of ``#`` is the frame number,
zero-padded to the run's length (``shot.####.exr`` → ``shot.0007.exr``; a
negative frame keeps its sign: ``shot.-007.exr``). A name without ``#`` gets
``.####`` before its extension when it must name several frames.
"""

from __future__ import annotations

import copy
import math
import re
from dataclasses import dataclass
from typing import Any

_RANGE = re.compile(r"^\s*(-?\d+)\s*(?:-\s*(-?\d+)\s*(?:[xX:]\s*(\d+))?)?\s*$")
_HASHES = re.compile(r"#+")


class FrameRangeError(ValueError):
    """A range or pattern that cannot be used; the message names the option."""


@dataclass(frozen=True)
class FrameRange:
    start: int
    end: int
    step: int = 1

    def frames(self) -> range:
        return range(self.start, self.end + 1, self.step)

    def __str__(self) -> str:
        if self.start == self.end:
            return str(self.start)
        return f"{self.start}-{self.end}" + (f"x{self.step}" if self.step != 1 else "")


def parse_range(text: str, option: str = "--frames") -> FrameRange:
    """``A``, ``A-B`` or ``A-BxS`` as a `FrameRange`; `FrameRangeError` naming ``option`` otherwise."""
    m = _RANGE.match(text or "")
    if not m:
        raise FrameRangeError(f"{option}: {text!r} is not a frame range (A, A-B or A-BxS, e.g. 1-120x2)")
    start = int(m.group(1))
    end = int(m.group(2)) if m.group(2) is not None else start
    step = int(m.group(3)) if m.group(3) is not None else 1
    if end < start:
        raise FrameRangeError(f"{option}: {text!r} ends (at {end}) before it starts (at {start})")
    if step < 1:
        raise FrameRangeError(f"{option}: {text!r} has step {step}; the step must be at least 1")
    return FrameRange(start, end, step)


def apply_range(scene: dict, frames: FrameRange, option: str = "--frames") -> dict:
    """A copy of the scene document whose ``animation`` renders ``frames``.

    The range must lie inside the scene's own animation range (a scene without
    ``animation`` has no frames to pick from); `FrameRangeError` otherwise.
    """
    anim = scene.get("animation") if isinstance(scene, dict) else None
    if not isinstance(anim, dict):
        raise FrameRangeError(f"{option}: the scene has no animation block, so it has no frames to pick (it renders as a still)")
    lo, hi = _frame_number(anim, "start", option), _frame_number(anim, "end", option)
    if frames.start < lo or frames.end > hi:
        raise FrameRangeError(f"{option}: {frames} is outside the scene's animation frames {lo}-{hi}")
    out = copy.deepcopy(scene)
    out["animation"].update(start=frames.start, end=frames.start + (len(frames.frames()) - 1) * frames.step, step=frames.step)
    return out


def _frame_number(anim: dict, name: str, option: str) -> int:
    """The document's ``animation.<name>`` (not validated yet: the API does that), or `FrameRangeError`: a string,
    null, list or 1e400 there was a traceback (int() of it) before the farm could name the field."""
    value = anim.get(name, 1)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value != int(value):
        raise FrameRangeError(f"{option}: the scene's animation.{name} is {value!r}, not a frame number")
    return int(value)


def has_pattern(name: str) -> bool:
    return "#" in name


def frame_name(pattern: str, frame: int) -> str:
    """``pattern`` with every run of ``#`` replaced by ``frame``, zero-padded to the run's length."""
    if not has_pattern(pattern):
        raise FrameRangeError(f"-o: {pattern!r} has no # to put the frame number in (e.g. out/shot.####.exr)")
    return _HASHES.sub(lambda m: _padded(frame, len(m.group(0))), pattern)


def _padded(frame: int, width: int) -> str:
    return f"-{abs(frame):0{max(1, width - 1)}d}" if frame < 0 else f"{frame:0{width}d}"


def sequence_pattern(name: str, padding: int = 4) -> str:
    """``name`` itself when it has ``#``; otherwise ``stem.####.ext`` (``padding`` hashes)."""
    if has_pattern(name):
        return name
    head, dot, ext = name.rpartition(".")
    if not dot or "/" in ext:
        return name + "." + "#" * padding
    return f"{head}.{'#' * padding}.{ext}"


def frame_numbers(job: dict[str, Any]) -> list[int]:
    """The scene frame numbers a job (as the API returns it) renders: one for a still."""
    n = int(job.get("frames") or 1)
    start, step = int(job.get("frame_start") or 1), int(job.get("frame_step") or 1)
    return [start + i * step for i in range(n)]
