"""The importers' refusal: a `SceneError` whose messages name the element.

A glTF element is named by its JSON path (``meshes[2].primitives[0].attributes.POSITION``),
an XML one by its tag, its line and its plugin (``<bsdf type="blendbsdf"> (line 12)``).
Being a `SceneError`, a refusal reads like any invalid scene: exit code 2 in the CLI,
422 from the API.
"""

from __future__ import annotations

from ..scene import SceneError


class ImportRefused(SceneError):
    """A file that cannot be imported; ``messages`` each name the element."""

    def __init__(self, messages: list[str] | str):
        super().__init__([messages] if isinstance(messages, str) else messages)
