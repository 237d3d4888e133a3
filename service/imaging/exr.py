"""The final frame as a multi-channel OpenEXR file, through OpenImageIO.

Channels: R G B A (float32, or half when ``film.half``), Z (depth), N.X N.Y
N.Z (world-space first-hit normal), albedo.R albedo.G albedo.B. The data
window is the crop (or the whole film); the display window is the film.
Metadata: ``clfarm:version``, ``clfarm:integrator``, ``clfarm:spp``,
``clfarm:filter``, ``clfarm:render_seconds``, ``clfarm:scene_sha256``, the
standard ``worldToCamera`` and ``worldToNDC`` matrices, and
``clfarm:camera_to_world``. The colour space: the standard ``chromaticities``
attribute (red, green, blue and white xy: linear sRGB / Rec. 709 primaries, D65
white, the film's RGB that `service.scene.spectra` converts spectra to) and
``clfarm:colorspace``.

With ``film.denoise`` the frame also has ``denoised.R denoised.G
denoised.B`` (Open Image Denoise's result, same type as R G B; the raw
channels are kept as rendered) and the attribute ``clfarm:denoiser``:
`write_frame` does both, for the farm's assembly and the in-process render
alike (service/imaging/denoise.py).

With adaptive sampling (``integrator.noise_threshold``) the frame also has
``spp``, the samples each pixel took (float32), and the attributes
``clfarm:noise_threshold`` and ``clfarm:spp_mean``; ``clfarm:spp`` is then the
most a pixel could take.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from ..imagefiles import write_image_bands
from ..scene.spectra import D65_WHITE, SRGB_PRIMARIES
from .assemble import Image

COLORSPACE = "linear sRGB (Rec. 709 primaries, D65 white)"
CHROMATICITIES = tuple(float(c) for xy in (*SRGB_PRIMARIES, D65_WHITE) for c in xy)  # rx ry gx gy bx by wx wy

COLOR_CHANNELS = ("R", "G", "B", "A")
AOV_CHANNELS = ("Z", "N.X", "N.Y", "N.Z", "albedo.R", "albedo.G", "albedo.B")


def frame_metadata(scene, render_seconds: float, version: str) -> dict:
    """The attributes a final EXR carries, from the scene that made it."""
    film, cam = scene.film, scene.camera
    view = cam.view_matrix()
    proj = cam.projection_matrix(film.width / film.height)
    return {
        "clfarm:version": version,
        "clfarm:integrator": scene.integrator.type,
        "clfarm:spp": int(scene.integrator.spp),
        "clfarm:filter": json.dumps(film.filter.model_dump(mode="json"), sort_keys=True),
        "clfarm:render_seconds": float(render_seconds),
        "clfarm:scene_sha256": scene.sha256(),
        "clfarm:scene_name": scene.name,
        # OpenEXR's standard attributes are row-vector matrices: store the transposes.
        "worldToCamera": view,
        "worldToNDC": proj @ view,
        "clfarm:camera_to_world": np.linalg.inv(view),
        "chromaticities": CHROMATICITIES,
        "clfarm:colorspace": COLORSPACE,
    }


def write_frame(path: str | os.PathLike, image: Image, scene, render_seconds: float, version: str) -> None:
    """The job's final EXR as its scene asks for it: metadata, half floats, and the denoised layer."""
    metadata = frame_metadata(scene, render_seconds, version)
    denoised = None
    if getattr(scene.film, "denoise", False):
        from .denoise import denoise_image, denoiser_name

        denoised = denoise_image(image)
        metadata["clfarm:denoiser"] = denoiser_name()
    spp = None
    threshold = getattr(scene.integrator, "noise_threshold", None)
    if threshold is not None and image.spp is not None:
        spp = image.spp
        metadata["clfarm:noise_threshold"] = float(threshold)
        metadata["clfarm:spp_mean"] = float(spp.mean()) if spp.size else 0.0
    write_exr(path, image, metadata, half=scene.film.half, denoised=denoised, spp=spp)


def write_exr(
    path: str | os.PathLike,
    image: Image,
    metadata: dict,
    half: bool = False,
    denoised: np.ndarray | None = None,
    spp: np.ndarray | None = None,
) -> None:
    """Write atomically: a temporary file in the same folder, then a rename.

    `denoised` ((h, w, 3), optional) becomes the channels ``denoised.R/G/B``;
    `spp` ((h, w), optional) the channel ``spp``."""
    import OpenImageIO as oiio

    path = Path(path)
    h, w = image.depth.shape
    channels: tuple[str, ...] = COLOR_CHANNELS + AOV_CHANNELS
    layers = [image.rgba, image.depth[..., None], image.normal, image.albedo]
    if denoised is not None:
        from .denoise import DENOISED_CHANNELS

        channels += DENOISED_CHANNELS
        layers.append(denoised)
    if spp is not None:
        channels += ("spp",)
        layers.append(spp[..., None])
    spec = oiio.ImageSpec(w, h, len(channels), oiio.FLOAT)
    spec.channelnames = channels
    if half:
        formats = [oiio.HALF] * 4 + [oiio.FLOAT] * len(AOV_CHANNELS) + ([oiio.HALF] * 3 if denoised is not None else [])
        formats += [oiio.FLOAT] if spp is not None else []
        spec.channelformats = tuple(formats)
    spec.x, spec.y = image.x0, image.y0
    spec.full_x, spec.full_y = 0, 0
    spec.full_width, spec.full_height = image.full_width, image.full_height
    # zlib level 1: 0.5 % larger than the default level and 1.6x faster to write (512x512x11: 70 vs 110 ms).
    spec.attribute("compression", "zip:1")
    for key, value in metadata.items():
        if isinstance(value, np.ndarray) and value.shape == (4, 4):
            spec.attribute(key, oiio.TypeDesc("matrix"), tuple(float(v) for v in value.T.ravel()))
        elif key == "chromaticities":
            spec.attribute(key, oiio.TypeDesc("float[8]"), tuple(float(v) for v in value))
        elif isinstance(value, bool):
            spec.attribute(key, int(value))
        else:
            spec.attribute(key, value)
    # The channels are interleaved a band of scanlines at a time (whole zip blocks of 16 lines): the
    # interleaved whole frame (and an astype copy of it) was 2 x 60 bytes a pixel, 7.5 GiB at max_pixels.
    step = max(16, (BAND_PIXELS // max(1, w)) // 16 * 16)
    write_image_bands(
        path, spec, ((y, np.concatenate([a[y : y + step] for a in layers], axis=-1, dtype=np.float32)) for y in range(0, h, step))
    )


BAND_PIXELS = 1 << 18
"""Pixels of the EXR `write_exr` interleaves at once."""


def read_exr(path: str | os.PathLike) -> tuple[dict[str, np.ndarray], dict]:
    """(channels by name, attributes) of an EXR file; used by tests and tools."""
    import OpenImageIO as oiio

    inp = oiio.ImageInput.open(str(path))
    if inp is None:
        raise OSError(f"cannot read {path}: {oiio.geterror()}")
    try:
        spec = inp.spec()
        px = np.asarray(inp.read_image(0, 0, 0, spec.nchannels, oiio.FLOAT), np.float32)
        px = px.reshape(spec.height, spec.width, spec.nchannels)
        channels = {name: px[..., i] for i, name in enumerate(spec.channelnames)}
        attrs = {a.name: a.value for a in spec.extra_attribs}
        attrs["__window__"] = (spec.x, spec.y, spec.width, spec.height, spec.full_width, spec.full_height)
        attrs["__formats__"] = {name: str(spec.channelformat(i)) for i, name in enumerate(spec.channelnames)}
        return channels, attrs
    finally:
        inp.close()
