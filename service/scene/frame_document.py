"""The scene document of one frame: what ``clfarm render --frame K`` hands to the still path.

`frame_document` validates the user's document, evaluates it at frame K
(`timeline.scene_at`) and gives back the still as JSON data, which every path
that renders a still (in process, or through a farm) takes as it is: file
references stay as written, relative to the scene's folder. It lives apart
from `timeline` because it stands on `scene.validate_scene`, and the scene
module stands on `timeline` for its checks.
"""

from __future__ import annotations

from typing import Any

from .errors import SceneError
from .limits import DEFAULT_LIMITS, Limits
from .scene import validate_scene
from .timeline import scene_at


def frame_document(data: Any, frame: int | None, limits: Limits = DEFAULT_LIMITS) -> Any:
    """The scene document of frame ``frame`` as JSON data (the document itself when ``frame`` is None).

    Raises `SceneError` for an invalid scene or a frame outside its range.
    """
    if frame is None:
        return data
    scene = validate_scene(data, limits)
    if scene.animation is None and frame != 1:  # (as `submit --frames` says of a still: no frames to pick)
        raise SceneError([f"frame: {frame} is not a frame of the scene: it has no animation block, so its one frame is 1 (a still)"])
    return scene_at(scene, frame, limits).model_dump(mode="json")
