"""Denoising an assembled frame with Intel Open Image Denoise (OIDN).

The frame's own AOVs are the denoiser's guides: ``albedo.R/G/B`` (first-hit
reflectance) and ``N.X/Y/Z`` (first-hit world-space normal), box averages
over each pixel's samples (docs/outputs.md), which is what OIDN's ``RT``
filter takes as its albedo and normal images. The colour is the filtered
radiance, HDR (``hdr=True``): OIDN wants it non-negative, so the Mitchell
filter's small negative lobes are clipped to 0 for the denoiser only.

The result goes next to the raw image, never over it: `write_exr` stores it
as the channels ``denoised.R denoised.G denoised.B`` and keeps R G B A as
rendered, so a compositor can choose, and the raw render stays the truth the
tests compare.

OIDN assumes that every pixel's noise is its own. A reconstruction filter
wider than a pixel (the default Gaussian of radius 2) splats each sample into
its neighbours, the noise comes out in blotches, and OIDN keeps them as
detail; with ``film.filter: {"type": "box"}`` it removes nearly all of it
(the 16-spp Cornell box: RMSE to the 4096-spp reference 0.019 raw, 0.003
denoised, away from the light's edge). ``film.denoise``'s description says so.

`pyoidn` is an optional dependency (the ``denoise`` extra, and the ``test``
extra where it has wheels): it ships binary wheels for x86-64 Linux and
Windows only, and only the process that assembles frames (the API, or the
CLI rendering in process) needs it, never a worker. `available()` says
whether it is installed; `denoise_rgb` raises `DenoiserMissing` with the
command to install it when it is not.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..scene.limits import DEFAULT_LIMITS
from .assemble import Image

DENOISED_CHANNELS = ("denoised.R", "denoised.G", "denoised.B")
INSTALL_HINT = "pip install pyoidn (or clfarm's 'denoise' extra; wheels exist for x86-64 Linux and Windows)"


class DenoiserMissing(RuntimeError):
    """Denoising was asked for and Open Image Denoise (pyoidn) is not installed here."""

    def __init__(self) -> None:
        super().__init__(f"denoising needs Intel Open Image Denoise, which is not installed here: {INSTALL_HINT}")


def available() -> bool:
    """Whether pyoidn imports in this process."""
    try:
        import pyoidn  # noqa: F401
    except ImportError:
        return False
    return True


def denoise_rgb(color: np.ndarray, albedo: np.ndarray | None = None, normal: np.ndarray | None = None) -> np.ndarray:
    """(h, w, 3) float32 denoised radiance from (h, w, 3) linear HDR colour and its guides."""
    try:
        import pyoidn
    except ImportError:
        raise DenoiserMissing() from None
    color = np.ascontiguousarray(np.maximum(np.nan_to_num(color[..., :3], nan=0.0, posinf=0.0), 0.0), np.float32)
    guides = {}
    if albedo is not None:
        guides["albedo"] = np.ascontiguousarray(np.clip(albedo, 0.0, 1.0), np.float32)
    if normal is not None:
        guides["normal"] = np.ascontiguousarray(np.clip(normal, -1.0, 1.0), np.float32)
    return np.asarray(pyoidn.denoise(color, hdr=True, **guides), np.float32)


def denoise_image(image: Image) -> np.ndarray:
    """The denoised RGB of an assembled frame, guided by its albedo and normal AOVs."""
    return denoise_rgb(image.rgba[..., :3], image.albedo, image.normal)


MAX_CHANNELS = 64
"""Channels `denoise_exr` takes in one file: a clfarm frame has at most 18 (R G B A, Z, N, albedo, spp and
the denoised layer); a compositor's extra layers fit, a header claiming thousands does not."""


def _read_frame(source: str | os.PathLike, max_pixels: int):
    """(spec, (h, w, channels) float32 pixels) of a single-part scanline or tiled EXR, checked against
    hostile headers before a pixel is decoded; `ValueError` naming the file and what is wrong (one line)."""
    import OpenImageIO as oiio

    # Only the OpenEXR reader may open it: OpenImageIO opens whatever it can read, and an 8-bit PNG or
    # JPEG holds sRGB display values in [0, 1], which the HDR filter took as linear radiance (a denoised
    # layer of the wrong picture, exit 0). Converting one is not this command's job: it adds a layer to a
    # frame clfarm rendered, whose R G B are linear radiance and whose AOVs guide the filter.
    exr = oiio.ImageInput.create("openexr")
    if exr is None or not exr.valid_file(str(source)):
        raise ValueError(
            f"{source}: not an OpenEXR file (clfarm denoise takes a clfarm frame EXR, linear radiance; "
            "a PNG or JPEG holds display-referred sRGB values, not radiance)"
        )
    inp = oiio.ImageInput.open(str(source))
    if inp is None:
        raise ValueError(f"{source}: cannot be read as an image: {_first_line(oiio.geterror())}")
    try:
        # (a second part was dropped from the output without a word; a deep part read as flat and failed
        # at the write, an OSError traceback)
        if inp.seek_subimage(1, 0):
            raise ValueError(f"{source}: a multi-part EXR (clfarm denoise takes a single-part frame, as clfarm writes)")
        inp.seek_subimage(0, 0)
        spec = inp.spec()
        if spec.deep:
            raise ValueError(f"{source}: a deep EXR (clfarm denoise takes a flat frame: one sample per pixel)")
        w, h, n = int(spec.width), int(spec.height), int(spec.nchannels)
        if w < 1 or h < 1 or n < 1:
            raise ValueError(f"{source}: the image has no pixels")
        if w * h > max_pixels:  # a few bytes of header may claim any data window
            raise ValueError(f"{source}: its data window is {w}x{h} pixels, more than the limit max_pixels={max_pixels}")
        if n > MAX_CHANNELS:
            raise ValueError(f"{source}: {n} channels, more than the {MAX_CHANNELS} a frame EXR may have here")
        px = inp.read_image(0, 0, 0, n, oiio.FLOAT)
        if px is None or inp.has_error or np.size(px) != w * h * n:  # (was "cannot reshape array of size 1")
            raise ValueError(f"{source}: cannot decode the image (truncated or corrupt): {_first_line(inp.geterror())}")
        px = np.asarray(px, np.float32).reshape(h, w, n)
        return spec, px
    finally:
        inp.close()


def _first_line(message: str) -> str:
    return (message.strip().splitlines() or ["no reason given"])[0]


def denoise_exr(source: str | os.PathLike, target: str | os.PathLike, max_pixels: int = DEFAULT_LIMITS.max_pixels) -> np.ndarray:
    """Write `target`: the clfarm EXR `source` with ``denoised.R/G/B`` added (replaced if present).

    Every other channel, the windows and the metadata are copied as they are;
    returns the denoised pixels. Raises `ValueError` naming what the file lacks; a file that is not
    OpenEXR (a PNG, a JPEG: display-referred sRGB, not radiance) is refused, not converted, and so
    are a multi-part or deep EXR, a data window over ``max_pixels`` (the film's limit), more than
    `MAX_CHANNELS` channels, and a truncated or corrupt file (the decoder's reason). Half and float
    channels are both read; the layer is stored as R is. Non-finite colour values are 0 to the
    denoiser (R G B keep them as stored; a non-finite guide texel gives OIDN's result for 0 there,
    tested); normals without an albedo are not used (OIDN takes them only with one).
    """
    from ..imagefiles import write_image

    spec, px = _read_frame(source, max_pixels)
    names = list(spec.channelnames)

    def channels(wanted: tuple[str, ...], required: bool) -> np.ndarray | None:
        missing = [c for c in wanted if c not in names]
        if missing:
            if required:
                raise ValueError(f"{source}: has no channel {missing[0]} (a clfarm frame EXR has R G B A and its AOVs)")
            return None
        return px[..., [names.index(c) for c in wanted]]

    color = channels(("R", "G", "B"), required=True)
    assert color is not None
    albedo = channels(("albedo.R", "albedo.G", "albedo.B"), False)
    normal = channels(("N.X", "N.Y", "N.Z"), False) if albedo is not None else None
    denoised = denoise_rgb(color, albedo, normal)
    keep = [i for i, n in enumerate(names) if n not in DENOISED_CHANNELS]
    out_px = np.concatenate([px[..., keep], denoised], axis=-1)
    formats = [spec.channelformat(i) for i in keep] + [spec.channelformat(names.index("R"))] * 3
    import OpenImageIO as oiio

    out = oiio.ImageSpec(spec)
    out.nchannels = len(keep) + 3
    out.channelnames = tuple(names[i] for i in keep) + DENOISED_CHANNELS
    out.channelformats = tuple(formats)
    out.attribute("clfarm:denoiser", denoiser_name())
    write_image(Path(target), out, out_px)
    return denoised


def denoiser_name() -> str:
    try:
        from importlib.metadata import version

        return f"Intel Open Image Denoise (pyoidn {version('pyoidn')})"
    except Exception:
        return "Intel Open Image Denoise"
