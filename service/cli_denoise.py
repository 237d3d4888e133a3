"""``clfarm denoise IN.exr -o OUT.exr``: add the denoised layer to any clfarm frame EXR.

The same Open Image Denoise pass that ``film.denoise`` runs at assembly
(service/imaging/denoise.py), for a frame rendered without it: the output has
every channel and attribute of the input plus ``denoised.R/G/B``; R G B A are
copied as they are. ``-o`` may name the input itself (the write is atomic).
`service.cli` registers the command; this module imports nothing of the CLI.

The input must be OpenEXR: R G B are taken as linear HDR radiance, which a PNG or JPEG (8-bit
display-referred sRGB) is not, so one is refused (exit 2, naming it) rather than denoised as if it
were radiance. Denoise an 8-bit picture with a denoiser's LDR mode instead (OIDN's ``hdr=False``).

A hostile or damaged EXR is refused with one line naming it, before its pixels are decoded where the
header shows it: a multi-part or deep EXR, a data window over the film limit ``max_pixels`` (the
settings' limits), more than 64 channels; a truncated or corrupt file with the decoder's reason.
Half and float channels are both read.

Exit codes: 0 written; 2 the input is not an OpenEXR clfarm frame (or not readable, or refused as above), ``-o`` cannot be
written (checked before the denoiser runs), or pyoidn is not installed (the message says how
to install it).
"""

# Annotations are objects here, not strings (no `from __future__ import annotations`): typer reads
# this command's at every start, and strings it would compile first (~6 ms of each `clfarm` command's start-up).

from pathlib import Path

import typer
from rich.console import Console

console = Console(stderr=True)


def denoise(
    ctx: typer.Context,
    source: Path = typer.Argument(
        ..., help="a clfarm frame EXR (linear R G B and, ideally, the albedo and N AOVs); a PNG or JPEG is refused (sRGB, not radiance)"
    ),
    output: Path = typer.Option(..., "-o", "--output", help="the EXR to write (may be the input)"),
):
    """Denoise a frame EXR with Intel Open Image Denoise into extra channels denoised.R/G/B."""
    from .imaging.denoise import DenoiserMissing, denoise_exr
    from .output_files import OutputPathError, check_writable, give_to_user

    if not source.is_file():
        console.print(f"[red]{source}: no such file[/]", highlight=False)
        raise typer.Exit(2)
    try:  # (an unwritable -o was an OSError traceback, exit 1, after the whole denoise)
        check_writable("-o", output, image="frame")
    except OutputPathError as e:
        console.print(str(e), style="red", markup=False, highlight=False)
        raise typer.Exit(2) from None
    try:
        limits = getattr(ctx.obj, "limits", None)  # the Settings the CLI's callback read (CLFARM_LIMITS)
        denoise_exr(source, output, **({"max_pixels": limits.max_pixels} if limits is not None else {}))
        give_to_user(output)
    except (DenoiserMissing, ValueError) as e:
        console.print(f"[red]{e}[/]", highlight=False)
        raise typer.Exit(2) from None
    console.print(f"wrote {output} (denoised.R/G/B added)")
