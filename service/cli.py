"""The `clfarm` command line (typer + rich).

Farm client commands talk HTTP to the API named by ``--url`` / ``CLFARM_URL``:
``submit``, ``status``, ``watch``, ``fetch``, ``cancel``, ``retry``,
``workers``. ``serve`` and ``worker`` run the two kinds of farm process;
``up`` runs a whole farm here (Redis, API, N workers) until Ctrl-C.

``render SCENE -o OUT.exr`` goes through a farm: the configured one (when
``CLFARM_URL`` is set), else a temporary local farm that it starts and stops
(a private Redis on a unix socket, the API, a worker). ``--in-process``
renders in this process instead (the worker is imported only then).

The files a scene names (meshes, textures, the volume grid) must be inside
the scene file's folder, after resolving ``..`` and symlinks: a scene from
elsewhere cannot make ``submit`` upload ``~/.ssh/id_rsa``. ``--allow-outside-files``
lifts that for a scene you trust.

Every option that a setting backs shows its ``CLFARM_*`` variable and default
in ``--help`` (typer's ``envvar=``); `up` stops everything it started on
SIGINT (Ctrl-C), SIGTERM and SIGHUP alike.

Exit codes: 0 done; 1 the job failed or was cancelled; 2 bad input (the
scene's field-naming messages are printed); 3 the farm cannot be reached (or
`up` could not start it, or its API died).
"""

# Annotations are objects here, not strings (no `from __future__ import annotations`): typer reads
# every command's at every start, and strings it would compile first (~6 ms of each `clfarm` command's start-up).

import os

# (with CLFARM_TIMELINE=1 its import is the timeline's first mark: service/startup_timeline.py)
from . import startup_timeline  # isort: split

# numpy's BLAS would start a thread per core that spins while the render's PoCL threads work
# (~3.5 % of an in-process render's CPU samples); the CLI does no large linear algebra. Set before
# anything imports numpy; a user's own OPENBLAS_NUM_THREADS wins.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

# first: the collector is paused while the CLI's dependencies import (service/startup_gc.py)
from . import startup_gc  # isort: split

import contextlib
import json
import re
import signal
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer
from rich.console import Console
from rich.markup import escape

from .cli_denoise import denoise as denoise_command
from .logging_setup import configure_logging
from .settings import Settings, without_password

# rich's progress bars and tables (~15 ms of imports) are imported by the commands that show them
if TYPE_CHECKING:
    from rich.table import Table

startup_timeline.mark("cli: imports done")
app = typer.Typer(add_completion=False, no_args_is_help=True, help="clfarm: a distributed OpenCL render farm.")
console = Console(stderr=True)
out = Console()

EXIT_FAILED, EXIT_BAD_INPUT, EXIT_UNREACHABLE = 1, 2, 3
EXIT_INTERRUPTED = 130  # Ctrl-C: 128 + SIGINT, as a shell reports a process SIGINT ended
# Workers one machine's `clfarm up` or temporary farm starts, at most: each is a Python process with its own
# device (--workers 100000 went on forking until the machine ran out of memory).
MAX_LOCAL_WORKERS = 256
API_RESTART_AFTER_S = 5.0  # `up` starts a dead API again unless it died this soon after it was ready


# -- settings -----------------------------------------------------------------------------
def _default(name: str) -> str:
    """A setting's default as --help shows it (the Settings class is the one place defaults live)."""
    field = Settings.model_fields[name]
    return str(field.default_factory() if field.default_factory is not None else field.default)  # type: ignore[call-arg]


def _show_version(value: bool) -> None:
    if value:
        from . import __version__

        out.print(f"clfarm {__version__}", highlight=False)
        raise typer.Exit()


@app.callback()
def _global(
    ctx: typer.Context,
    url: str | None = typer.Option(None, "--url", envvar="CLFARM_URL", help="API of a running farm"),
    redis_url: str | None = typer.Option(None, "--redis-url", envvar="CLFARM_REDIS_URL", help="the farm's Redis"),
    token: str | None = typer.Option(None, "--token", envvar="CLFARM_TOKEN", help="bearer token"),
    data: Path | None = typer.Option(None, "--data", envvar="CLFARM_DATA", show_default=_default("data"), help="storage directory"),
    version: bool = typer.Option(False, "--version", callback=_show_version, is_eager=True, help="print the version and exit"),
):
    """Flags override the CLFARM_* environment variables (one Settings class)."""
    overrides = {k: v for k, v in {"url": url, "redis_url": redis_url, "token": token, "data": data}.items() if v is not None}
    try:
        ctx.obj = Settings(**overrides)
    except ValueError as e:  # a CLFARM_* variable that does not parse: was a traceback (exit 1)
        console.print(f"[red]bad settings[/]: {_settings_error(e)}", highlight=False)
        raise typer.Exit(EXIT_BAD_INPUT) from None
    startup_timeline.mark("settings read")


def _settings_error(e: ValueError) -> str:
    """The variables a Settings error names (CLFARM_MAX_UPLOAD_BYTES: Input should be ...), or its message."""
    from pydantic import ValidationError

    if not isinstance(e, ValidationError):
        # pydantic-settings' SettingsError: 'error parsing value for field "limits" from source "EnvSettingsSource"'
        # (a model-typed field's variable is JSON): name the variable and its text
        field = re.search(r'error parsing value for field "(\w+)" from source "EnvSettingsSource"', str(e))
        if field is None:
            return str(e)
        var = f"CLFARM_{field.group(1).upper()}"
        return f"{var}: {os.environ.get(var, '')!r} is not JSON (the field {field.group(1)!r} takes a JSON value)"
    return "; ".join(f"CLFARM_{'_'.join(map(str, err['loc'])).upper()}: {err['msg']}" for err in e.errors())


def _settings(ctx: typer.Context, **more) -> Settings:
    s: Settings = ctx.obj or Settings()
    return s.model_copy(update={k: v for k, v in more.items() if v is not None}) if more else s


def _client(settings: Settings):
    from .client import FarmClient

    if not settings.url:
        console.print("[red]no farm configured[/]: set CLFARM_URL or pass --url (or run `clfarm up`)")
        raise typer.Exit(EXIT_UNREACHABLE) from None
    return FarmClient(settings.url, settings.token)


def _exit_on_farm_error(e: Exception) -> None:
    """typer.Exit for an error of the farm client (the API's answer, or no answer). Its modules
    (httpx: ~0.2 s of imports) are loaded only by commands that talk to a farm, so an error of
    theirs can only come when they are loaded: ``render --in-process`` never imports them."""
    import sys

    client, httpx = sys.modules.get("service.client"), sys.modules.get("httpx")
    if client is not None and isinstance(e, client.FarmError):
        console.print(f"[red]{e.detail}[/]", highlight=False)
        for m in e.errors:
            if m not in e.detail:  # (a refusal's detail often is its one error behind the job's id: printed twice)
                console.print(f"  {m}", markup=False, highlight=False)
        raise typer.Exit(EXIT_BAD_INPUT if 400 <= e.status < 500 else EXIT_UNREACHABLE) from None
    if httpx is not None and isinstance(e, httpx.TransportError):
        # where it looked, and what to do: "cannot reach the farm: [Errno 111] Connection refused" named
        # neither, and a stale CLFARM_URL (a farm stopped, another port) looked like a farm that is down
        try:
            url = e.request.url
            where = f" at {url.scheme}://{url.netloc.decode()}"
        except RuntimeError:  # (an error raised before its request was made)
            where = ""
        console.print(
            f"[red]cannot reach the farm[/]{where}: {e} (is it running? `clfarm up` starts one; CLFARM_URL or --url names it)",
            highlight=False,
        )
        raise typer.Exit(EXIT_UNREACHABLE) from None


def _fail_on_errors(fn):
    """Print farm and scene errors plainly (no traceback) with the right exit code."""
    import functools

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        from .frame_ranges import FrameRangeError
        from .output_files import OutputPathError
        from .scene import SceneError

        try:
            return fn(*args, **kwargs)
        except OutputPathError as e:  # -o or --preview cannot be written (checked before the render)
            console.print(str(e), style="red", markup=False, highlight=False)
            raise typer.Exit(EXIT_BAD_INPUT) from None
        except SceneError as e:
            if all(m.startswith("-") for m in e.messages):  # an option's value (--resolution 64, --camera x, -D n=1): the scene is fine
                for m in e.messages:
                    console.print(m, style="red", markup=False, highlight=False)
                raise typer.Exit(EXIT_BAD_INPUT) from None
            console.print("[red]the scene is invalid:[/]")
            for m in e.messages:
                console.print(f"  {m}", markup=False, highlight=False)
            raise typer.Exit(EXIT_BAD_INPUT) from None
        except FileNotFoundError as e:
            console.print(f"[red]{e}[/]")
            raise typer.Exit(EXIT_BAD_INPUT) from None
        except FrameRangeError as e:  # --frames, --frame, an -o pattern
            console.print(str(e), style="red", markup=False, highlight=False)  # the user's text may hold [ ]
            raise typer.Exit(EXIT_BAD_INPUT) from None
        except ValueError as e:  # a file the scene names does not parse (mesh, terrain points, texture, volume grid)
            from worker.texture_atlas import TextureLimitError  # an in-process render's count of the images' texels

            from .scene.meshfile import MeshFileError
            from .scene.terrainfile import TerrainFileError
            from .scene.texturefile import TextureFileError
            from .scene.volumefile import VolumeFileError

            if not isinstance(e, (MeshFileError, TextureFileError, VolumeFileError, TerrainFileError, TextureLimitError)):
                raise
            console.print(f"[red]a file the scene names cannot be used:[/] {e}", highlight=False)
            raise typer.Exit(EXIT_BAD_INPUT) from None
        except Exception as e:
            _exit_on_farm_error(e)
            raise

    return wrapper


# -- importing (glTF, Mitsuba XML: service/importers/cli_commands.py) --------------------------
_RESOLUTION = typer.Option(None, "--resolution", help="the film's WxH (e.g. 64x64; a clfarm scene's crop scales with it)")
_CAMERA = typer.Option(None, "--camera", help="importing: the camera (glTF) or sensor id (Mitsuba) to render")
_INTEGRATOR = typer.Option(None, "--integrator", help="importing: path or photon instead of the file's integrator")
_DEFINES = typer.Option(
    None, "-D", metavar="NAME=VALUE", help="importing Mitsuba XML: a parameter name=value (repeatable; refused where no $name uses it)"
)


def _fps_in_range(value: float) -> float:
    # checked here, not by typer's min/max: the range would widen --help's option table past 80 columns
    if not 0.001 <= value <= 1000.0:
        raise typer.BadParameter("must be from 0.001 to 1000 (frames per second)", param_hint="--fps")
    return value


_FPS = typer.Option(
    24.0,
    "--fps",
    metavar="FPS",
    callback=lambda v: _fps_in_range(v),
    show_default=True,
    help="importing a glTF animation: frames per second, 0.001 to 1000 (second t is frame 1 + t·fps)",
)


def _refuse_import_options(ctx: typer.Context, scene: Path) -> None:
    """Exit 2 when options that act only on an import (--camera, --integrator, -D, --fps) come with a
    clfarm scene JSON: they were ignored (--resolution, which was too, sets a clfarm scene's film now)."""
    if scene.suffix.lower() in (".gltf", ".glb", ".xml", ".obj"):  # (service.importers.FORMATS, not imported for a JSON)
        return
    given = [
        name
        for param, name in (
            ("camera", "--camera"),
            ("integrator", "--integrator"),
            ("defines", "-D"),
            ("fps", "--fps"),
        )
        # (by name: typer carries its own copy of click, whose ParameterSource is not click's)
        if getattr(ctx.get_parameter_source(param), "name", "DEFAULT") != "DEFAULT"
    ]
    if given:
        said = (
            f"{', '.join(given)}: only for a file that is imported (.gltf, .glb, .xml, .obj); {scene} is a clfarm scene: "
            "set its camera and integrator in the JSON (--spp, --resolution and --frame apply to both)"
        )
        console.print(said, style="red", markup=False, highlight=False)
        raise typer.Exit(EXIT_BAD_INPUT)


@app.command("import")
@_fail_on_errors
def import_file(
    ctx: typer.Context,
    file: Path = typer.Argument(..., help="a glTF 2.0 (.gltf, .glb), Mitsuba 3 (.xml) or Wavefront OBJ (.obj, its MTL beside it) scene"),
    output: Path = typer.Option(..., "-o", "--output", help="the clfarm scene JSON to write (its files go beside it)"),
    spp: int | None = typer.Option(None, "--spp", min=1, metavar="N", help="override the samples per pixel (>= 1)"),
    resolution: str | None = _RESOLUTION,
    camera: str | None = _CAMERA,
    integrator: str | None = _INTEGRATOR,
    defines: list[str] | None = _DEFINES,
    fps: float = _FPS,
):
    """Convert a glTF 2.0, Mitsuba 3 or Wavefront OBJ (+MTL) scene into a clfarm scene JSON and the files it needs; prints the warnings."""
    from .importers.cli_commands import import_to, options_of
    from .output_files import check_writable

    check_writable("-o", output)  # (a folder as -o was an IsADirectoryError traceback once the file was imported)
    written = import_to(file, output, options_of(spp, resolution, camera, integrator, defines, fps), _settings(ctx).limits)
    console.print(f"wrote {output} and {len(written) - 1} file(s) beside it")


# -- submitting and watching ----------------------------------------------------------------
def _submit(
    settings: Settings,
    client,
    scene_path: Path,
    priority: int,
    spp: int | None,
    client_token: str | None,
    allow_outside: bool,
    no_cache: bool = False,
    require_tags: str | None = None,
    frames: str | None = None,
    resolution: str | None = None,
) -> dict:
    from .cli_frames import with_frames
    from .client import prepare_scene
    from .scene_files import apply_overrides, load_scene_file

    data = with_frames(apply_overrides(load_scene_file(scene_path), spp, resolution), frames)
    data = prepare_scene(data, scene_path.parent, client, settings.limits, allow_outside=allow_outside)
    return client.submit(data, priority=priority, client_token=client_token, no_cache=no_cache, require_tags=require_tags)


def _watch(client, job_id: str, quiet: bool = False) -> dict:
    """Follow the job's events with a tile progress bar (a sequence's: also frames done / total
    and the current frame's tiles); returns the final job."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from .cli_frames import FrameBars

    with Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[unit]}"),
        TimeElapsedColumn(),
        console=console,
        transient=False,
        disable=quiet,
    ) as bar:
        task = bar.add_task(f"{job_id} queued", total=None, unit="tiles")
        photons = None  # a second bar for the photon pass of a photon job
        frame_bars = FrameBars(bar, client, job_id)  # a sequence's frames and current frame

        def photon_bar(done: int, total: int) -> None:
            nonlocal photons
            if photons is None:
                photons = bar.add_task(f"{job_id} photon pass", total=total, unit="photon tasks")
            bar.update(photons, total=total, completed=done)

        for kind, data in client.events(job_id):
            if kind == "snapshot":
                frame_bars.snapshot(data)
            else:
                frame_bars.event(kind, data)
            if kind == "snapshot":
                bar.update(
                    task,
                    total=data["counts"]["total"],
                    completed=data["counts"]["done"],
                    description=f"{job_id} {data['state']}" + (f" ({data['stage']})" if data.get("stage") else ""),
                )
                if data.get("photon_counts"):
                    photon_bar(data["photon_counts"]["done"], data["photon_counts"]["total"])
            elif kind == "progress":
                bar.update(task, total=data["total"], completed=data["done"])
            elif kind == "preparing":
                where = _task_name(data)
                bar.update(task, description=f"{job_id} preparing the scene: {data.get('phase')} ({where}, {data.get('worker')})")
            elif kind == "photon" and data.get("state") == "done":
                photon_bar(data["done"], data["total"])
            elif kind == "stage":
                bar.update(task, description=f"{job_id} {data['stage']}")
                if not quiet and data["stage"] == "gather" and "index" in data:  # a photon sequence: one frame's photons
                    bar.console.print(
                        f"frame {data['frame']}: its photons are traced, its gather tiles start "
                        f"({data['frames_gathering']}/{data['frames']} frames gathering)",
                        highlight=False,
                    )
                elif not quiet and data["stage"] == "gather":
                    bar.console.print("photon pass done: the gather tiles start", highlight=False)
            elif kind == "state":
                bar.update(task, description=f"{job_id} {data['state']}")
            elif kind == "error" and not quiet:
                where = f"{_task_name(data)} on {data.get('worker')}: " if "tile" in data or "task" in data else ""
                bar.console.print(f"[yellow]{where}{data.get('message')}[/]", highlight=False)
            elif kind == "suspended" and not quiet:
                bar.console.print(f"[yellow]{job_id} {'suspended' if data.get('suspended') else 'resumed'}[/]", highlight=False)
            elif kind == "priority" and not quiet:
                bar.console.print(f"{job_id} priority {data.get('previous')} -> {data.get('priority')}", highlight=False)
            elif kind == "takeover" and not quiet:
                bar.console.print(
                    f"[yellow]{_task_name(data)}: {data.get('previous')} went silent; " f"taken over by {data['worker']}[/]",
                    highlight=False,
                )
    return client.job(job_id, tiles=False)


def _task_name(event: dict) -> str:
    return f"tile {event['tile']}" if "tile" in event else f"{event.get('kind', 'task')} task {event.get('task')}"


def preparation_line(job: dict) -> str:
    """What preparing the job's scenes cost the workers (`Job.frames_prepared`, ``frames_reused``, ``prepare_seconds``)."""
    return (
        f"preparation: {job.get('frames_prepared', 0)} prepared, {job.get('frames_reused', 0)} reused from the frame before, "
        f"{job.get('prepare_seconds', 0.0):.2f} s in all"
    )


def _report_end(job: dict) -> int:
    if job["state"] == "done":
        return 0
    console.print(f"[red]job {job['id']} {job['state']}[/]" + (f": {job['error']}" if job.get("error") else ""), highlight=False)
    for line in job.get("log", [])[-10:]:
        console.print(f"  {line}", markup=False, highlight=False)
    return EXIT_FAILED


# status lists the rendering and failed tiles of a job of up to this many (one page of GET /v1/jobs/{id}):
# a bigger job's status is its counts and frames, read without tiles.
STATUS_TILES_MAX = 10_000
_ALLOW_OUTSIDE_HELP = "also upload files the scene names outside its own folder (through .. , an absolute path or a symlink)"


@app.command()
@_fail_on_errors
def submit(
    ctx: typer.Context,
    scene: Path = typer.Argument(
        ..., help="a clfarm scene JSON (the files it names by path are uploaded), or a .gltf/.glb/.xml/.obj to import first"
    ),
    priority: int = typer.Option(50, "--priority", "-p", min=0, max=100, help="0-100, higher first"),
    spp: int | None = typer.Option(None, "--spp", min=1, metavar="N", help="override the samples per pixel (>= 1)"),
    client_token: str | None = typer.Option(None, "--client-token", help="idempotency key: resubmitting returns the same job"),
    wait: bool = typer.Option(False, "--wait", help="watch until the job ends"),
    allow_outside: bool = typer.Option(False, "--allow-outside-files", help=_ALLOW_OUTSIDE_HELP),
    no_cache: bool = typer.Option(False, "--no-cache", help="render again even if you have a done job of this scene"),
    require_tags: str | None = typer.Option(
        None, "--require-tags", help="comma-separated worker tags (big-mem,avx512): only workers with all of them render it"
    ),
    frames: str | None = typer.Option(
        None, "--frames", help="render these frames of the scene's animation: A, A-B or A-BxS (every S-th), inclusive (e.g. 1-120x2)"
    ),
    resolution: str | None = _RESOLUTION,
    camera: str | None = _CAMERA,
    integrator: str | None = _INTEGRATOR,
    defines: list[str] | None = _DEFINES,
    fps: float = _FPS,
):
    """Upload the files the scene names (meshes, textures, volume grid) and submit it (a .gltf/.glb/.xml/.obj is
    imported first); prints the job id."""
    _refuse_import_options(ctx, scene)
    from .importers import format_of
    from .importers.cli_commands import options_of, submit_importable

    settings = _settings(ctx)
    with _client(settings) as client:
        if format_of(scene) is not None:
            if frames is not None:
                raise typer.BadParameter("--frames applies to a clfarm scene JSON (import the file first: clfarm import)")
            options = options_of(spp, resolution, camera, integrator, defines, fps)
            res = submit_importable(client, scene, options, settings.limits, priority, client_token, require_tags)
        else:
            res = _submit(settings, client, scene, priority, spp, client_token, allow_outside, no_cache, require_tags, frames, resolution)
            _show_job_warnings(res)  # (what the farm's mesh readers left out, naming the shape and line)
        out.print(res["id"])
        if wait:
            raise typer.Exit(_report_end(_watch(client, res["id"])))


JOB_STATES = ("queued", "running", "assembling", "done", "failed", "cancelled")
"""service.jobs.JobState's values (not imported: pydantic's models are no start-up cost of `clfarm status`)."""


def _job_state(value: str | None) -> str | None:
    # checked here: the API's refusal named its own query parameter, `query.status`, not --state
    if value is not None and value not in JOB_STATES:
        raise typer.BadParameter(f"{value!r} is not a job state: {', '.join(JOB_STATES)}", param_hint="--state")
    return value


@app.command()
@_fail_on_errors
def status(
    ctx: typer.Context,
    job: str | None = typer.Argument(None, help="a job id; without it, the recent jobs"),
    state: str | None = typer.Option(
        None,
        "--state",
        callback=lambda v: _job_state(v),
        help="list only jobs in this state: queued, running, assembling, done, failed or cancelled",
    ),
    limit: int = typer.Option(20, "--limit", min=1, max=500, help="list at most this many jobs, newest first"),
    as_json: bool = typer.Option(False, "--json", help="print the API's JSON"),
):
    """A job's state, counts and failing tiles, or a table of recent jobs."""
    with _client(_settings(ctx)) as client:
        if job is None:
            page = client.jobs(status=state, limit=limit)
            if as_json:
                out.print_json(json.dumps(page))
                return
            from rich.table import Column, Table

            # the id whole whatever the terminal's width: it is what every other command takes (a 70-column
            # pane cut it to "d699172177…", which no command could be given)
            ids = Column("id", no_wrap=True, min_width=max((len(j["id"]) for j in page["jobs"]), default=2))
            table = Table(ids, "name", "state", "priority", "tiles", "error")
            for j in page["jobs"]:
                c = j["counts"]
                state = j["state"] + (" (suspended)" if j.get("suspended") else "")
                note = j.get("error") or j.get("waiting_for") or ""
                table.add_row(j["id"], j["name"], state, str(j["priority"]), f"{c['done']}/{c['total']}", note[:60])
            out.print(table)
            return
        j = client.job(job, tiles=False)
        if j["counts"]["total"] <= STATUS_TILES_MAX:  # a big job's tiles: GET ?tiles_from= pages, or a frame's
            j = client.job(job)
        if as_json:
            out.print_json(json.dumps(j))
            return
        c = j["counts"]
        stage = f"  stage {j['stage']}" if j.get("stage") else ""
        waiting = f", {c['waiting']} waiting" if c.get("waiting") else ""
        cancelled = f", {c['cancelled']} cancelled" if c.get("cancelled") else ""
        out.print(
            f"[bold]{j['id']}[/] {j['name']}: [bold]{j['state']}[/]  priority {j['priority']}{stage}  "
            f"tiles {c['done']}/{c['total']} done, {c['rendering']} rendering, {c['queued']} queued{waiting}, "
            f"{c['failed']} failed{cancelled}",
            highlight=False,
        )
        if int(j.get("frames") or 1) > 1:
            last = j["frame_start"] + (j["frames"] - 1) * j["frame_step"]
            out.print(
                f"  frames {j['frames_done']}/{j['frames']} done (frames {j['frame_start']}-{last}"
                + (f"x{j['frame_step']}" if j["frame_step"] != 1 else "")
                + f", {j['frame_tiles']} tiles each; BVH builds {j['bvh_builds']}, refits {j.get('bvh_refits', 0)})",
                highlight=False,
            )
        if j.get("frames_prepared") or j.get("frames_reused"):
            out.print(f"  {preparation_line(j)}", highlight=False)
        pc = j.get("photon_counts")
        if pc:
            out.print(
                f"  photon tasks {pc['done']}/{pc['total']} done, {pc['rendering']} rendering, {pc['queued']} queued, "
                f"{pc['failed']} failed",
                highlight=False,
            )
            if int(j.get("frames") or 1) > 1:  # each frame gathers once its own photons are traced
                gathering = int(j.get("frames_gathering") or 0)
                out.print(
                    f"  frames: {gathering}/{j['frames']} gathering (their photons traced), {j['frames'] - gathering} tracing photons",
                    highlight=False,
                )
        if j.get("require_tags"):
            out.print(f"  requires worker tags: {','.join(j['require_tags'])}", highlight=False)
        if j.get("suspended"):
            out.print("  [yellow]suspended[/]: tiles in hand finish, no new ones start (clfarm resume)", highlight=False)
        if j.get("waiting_for"):
            out.print(f"  [yellow]waiting:[/] {j['waiting_for']}", highlight=False)
        if j.get("error"):
            out.print(f"[red]error:[/] {j['error']}", highlight=False)
        for t in j.get("photon_tasks") or []:
            if t["state"] in ("rendering", "failed") or t.get("error"):
                out.print(
                    f"  photon task {t['index']} (pass {t['pass_index']} chunk {t['chunk']}): {t['state']} "
                    f"attempts {t['attempts']} worker {t.get('worker')}" + (f" error: {t['error']}" if t.get("error") else ""),
                    highlight=False,
                )
        for t in j.get("tiles") or []:
            if t["state"] in ("rendering", "failed") or t.get("error"):
                out.print(
                    f"  tile {t['index']}: {t['state']} attempts {t['attempts']} worker {t.get('worker')}"
                    + (f" error: {t['error']}" if t.get("error") else ""),
                    highlight=False,
                )


@app.command()
@_fail_on_errors
def watch(ctx: typer.Context, job: str = typer.Argument(...)):
    """Live tile progress from the job's event stream, until it ends."""
    with _client(_settings(ctx)) as client:
        first = client.job(job, tiles=False)
        if first.get("waiting_for"):
            console.print(f"[yellow]{job} waiting: {first['waiting_for']}[/]", highlight=False)
        last = _watch(client, job)
        if int(last.get("frames") or 1) > 1:
            console.print(f"{job} {preparation_line(last)}", highlight=False)
        raise typer.Exit(_report_end(last))


@app.command()
@_fail_on_errors
def fetch(
    ctx: typer.Context,
    job: str = typer.Argument(...),
    output: Path = typer.Option(
        ..., "-o", "--output", help="where to write the EXR; a sequence's: with # for the frame number (out/shot.####.exr)"
    ),
    preview: Path | None = typer.Option(None, "--preview", help="also write the PNG preview here (a sequence's: with #)"),
    frame: int | None = typer.Option(None, "--frame", help="only this frame (the scene's frame number)"),
):
    """Download a finished job's EXR; a sequence's frames, each run of # in -o being the zero-padded frame number."""
    from .cli_frames import fetch_frames
    from .frame_ranges import has_pattern
    from .output_files import check_fetched_format, check_writable

    check_fetched_format("-o", output, "frame")  # before the farm is asked anything (a pattern's suffix is its files')
    if preview:
        check_fetched_format("--preview", preview, "preview")
    with _client(_settings(ctx)) as client:
        if frame is None and not has_pattern(str(output)) and int(client.job(job, tiles=False).get("frames") or 1) == 1:
            check_writable("-o", output, "frame", fetched=True)
            if preview:
                check_writable("--preview", preview, "preview", fetched=True)
            size = client.fetch_image(job, output)  # a still, as ever
            if preview:
                client.fetch_preview(job, preview)
            console.print(f"wrote {output} ({size} bytes)" + (f" and {preview}" if preview else ""), highlight=False)
            return
        written = fetch_frames(client, job, output, frame, preview)
        total = sum(size for _, size in written)
        # the previews named too: the line was the same with --preview as without, as if none was written
        pngs = f" and their previews ({preview})" if preview and len(written) > 1 else f" and {preview}" if preview else ""
        if len(written) == 1:  # (it said "wrote 1 frame(s): f12.exr .. f12.exr")
            console.print(f"wrote {written[0][0]} ({total} bytes)" + pngs, highlight=False)
        else:
            console.print(f"wrote {len(written)} frame(s): {written[0][0]} .. {written[-1][0]} ({total} bytes)" + pngs, highlight=False)


@app.command()
@_fail_on_errors
def cancel(ctx: typer.Context, job: str = typer.Argument(...)):
    """Cancel a queued or running job (rendering workers stop within about a second)."""
    with _client(_settings(ctx)) as client:
        out.print(f"{job} {client.cancel(job)['state']}")


@app.command()
@_fail_on_errors
def retry(
    ctx: typer.Context,
    job: str = typer.Argument(...),
    frame: int | None = typer.Option(None, "--frame", help="render this frame of a sequence again (the scene's frame number)"),
    wait: bool = typer.Option(False, "--wait", help="watch until the job ends (exit 0 once it is done)"),
):
    """Requeue the unfinished tiles of a failed or cancelled job; with --frame, one frame of a sequence
    (its unfinished tiles, or all of them when it is done)."""
    with _client(_settings(ctx)) as client:
        if frame is not None:
            from .cli_frames import check_frame

            check_frame(job, client.job(job, tiles=False), frame)
        res = client.retry(job) if frame is None else client.retry_frame(job, frame)
        out.print(f"{job} {res['state']}")
        if wait:  # as submit --wait: a script's `retry && fetch` had to poll status in between
            raise typer.Exit(_report_end(_watch(client, job)))


@app.command()
@_fail_on_errors
def delete(ctx: typer.Context, job: str = typer.Argument(...)):
    """Delete a job with its tiles and image (in any state but assembling; workers drop its tiles in hand)."""
    with _client(_settings(ctx)) as client:
        client.delete(job)
        out.print(f"{job} deleted")


@app.command()
@_fail_on_errors
def logs(
    ctx: typer.Context,
    job: str = typer.Argument(...),
    tile: int | None = typer.Option(None, "--tile", min=0, help="the log of each failed attempt of this tile"),
):
    """The job's log (workers' failures and takeovers), or with --tile N what the worker logged on each failed attempt of tile N."""
    with _client(_settings(ctx)) as client:
        if tile is None:
            lines = client.job(job, tiles=False).get("log") or []
            if not lines:  # (it printed nothing at all: a wrong command, or no log?)
                console.print(f"job {job} has no log: no worker failed or lost one of its tasks", markup=False, highlight=False)
            for line in lines:
                out.print(line, markup=False, highlight=False)
            return
        attempts = client.tile_log(job, tile)["attempts"]
        if not attempts:
            console.print(f"tile {tile} of job {job} has not failed")
        for a in attempts:
            out.print(f"== attempt {a['attempt']} on {a['worker']}: {a['error']}", markup=False, highlight=False)
            for line in a["lines"]:
                out.print(line, markup=False, highlight=False)


@app.command()
@_fail_on_errors
def refine(
    ctx: typer.Context,
    job: str = typer.Argument(...),
    spp: str = typer.Option(..., "--spp", help="+N: add N samples per pixel; N: refine to N in all"),
    wait: bool = typer.Option(False, "--wait", help="watch until the job ends (exit 0 once it is done)"),
):
    """Render a done job on to more samples per pixel; only the new samples are rendered (service/refine.py)."""
    import re

    text = spp.strip()
    if not re.fullmatch(r"\+?[0-9]+", text):  # (str.isdigit took "++4" and "²", and int() then raised)
        console.print(f"[red]--spp: must be +N (samples to add) or N (the new spp), not {spp!r}[/]", highlight=False)
        raise typer.Exit(2)
    if text.startswith("+") and int(text) < 1:
        console.print(f"--spp {spp}: add at least 1 sample per pixel", style="red", markup=False, highlight=False)
        raise typer.Exit(2)
    with _client(_settings(ctx)) as client:
        add = int(text) if text.startswith("+") else int(text) - int(client.job(job, tiles=False)["spp"])
        if add < 1:  # (the farm's 422 named body.add_spp, which the user never typed)
            has = int(text) - add
            said = f"--spp {spp}: job {job} has {has} samples per pixel already; refine to more, or add some with +N"
            console.print(said, style="red", markup=False, highlight=False)
            raise typer.Exit(2)
        done = client.refine(job, add)
        out.print(f"{job} {done['state']}: samples {done['first_sample']} to {done['spp']} per pixel")
        if wait:
            raise typer.Exit(_report_end(_watch(client, job)))


@app.command()
@_fail_on_errors
def priority(ctx: typer.Context, job: str = typer.Argument(...), value: int = typer.Argument(..., min=0, max=100, help="0-100")):
    """Change a queued or running job's priority: its queued tiles are reordered at once."""
    with _client(_settings(ctx)) as client:
        out.print(f"{job} priority {client.patch_job(job, priority=value)['priority']}")


@app.command()
@_fail_on_errors
def suspend(ctx: typer.Context, job: str = typer.Argument(...)):
    """Suspend a job: its tiles in hand finish, no new ones start."""
    with _client(_settings(ctx)) as client:
        j = client.patch_job(job, suspended=True)
        out.print(f"{job} {j['state']}, suspended")


@app.command()
@_fail_on_errors
def resume(ctx: typer.Context, job: str = typer.Argument(...)):
    """Resume a suspended job."""
    with _client(_settings(ctx)) as client:
        j = client.patch_job(job, suspended=False)
        out.print(f"{job} {j['state']}, resumed")


workers_app = typer.Typer(no_args_is_help=False, help="The farm's workers (live ones first); drain, disable, enable, remove.")
app.add_typer(workers_app, name="workers")


@workers_app.callback(invoke_without_command=True)
@_fail_on_errors
def workers(ctx: typer.Context, as_json: bool = typer.Option(False, "--json", help="print the API's JSON")):
    """The farm's workers (live ones first) and what they are doing; see the commands for operating them."""
    if ctx.invoked_subcommand is not None:
        return
    with _client(_settings(ctx)) as client:
        rows = client.workers()
        if as_json:
            out.print_json(json.dumps(rows))
            return
        out.print(workers_table(rows))


def workers_table(rows: list[dict], now: float | None = None) -> "Table":
    """The workers as a table that fits 80 columns (long ids and tags are cut with an ellipsis; the device is in --json)."""
    import time

    from rich.table import Table

    now = time.time() if now is None else now
    table = Table(pad_edge=False, box=None)
    for name, width, fixed in (("id", 16, False), ("state", 8, True), ("tags", 12, False), ("task", 18, False)):
        table.add_column(name, no_wrap=True, overflow="ellipsis", max_width=width, min_width=width if fixed else None)
    for name, width in (("done", 6), ("fail", 4), ("seen", 4)):
        table.add_column(name, justify="right", no_wrap=True, overflow="ellipsis", width=width)
    for w in rows:
        task = _worker_task(w).replace("tile ", "t").replace("photons ", "p")
        table.add_row(
            w["id"],
            w.get("state") or ("idle" if w["alive"] else "offline"),
            ",".join(w.get("tags") or []),
            f"{w['job']} {task}".strip() if w.get("job") else task,
            str(w["tiles_done"]),
            str(w["tiles_failed"]),
            # the farm's own age of it: a client whose clock is off read a live worker as seen an hour ago
            _age(w["seen_ago"] if "seen_ago" in w else now - w["last_seen"]),
        )
    return table


def _age(seconds: float) -> str:
    s = max(0, int(seconds))
    return f"{s}s" if s < 120 else f"{s // 60}m" if s < 7200 else f"{s // 3600}h"


def _control_worker(ctx: typer.Context, worker_id: str, action: str) -> None:
    with _client(_settings(ctx)) as client:
        w = client.control_worker(worker_id, action)
        out.print(f"{worker_id} {'removed' if w is None else w['state']}")


@workers_app.command("drain")
@_fail_on_errors
def workers_drain(ctx: typer.Context, worker_id: str = typer.Argument(..., metavar="ID")):
    """Finish the tile in hand, then claim nothing more; the worker exits once done."""
    _control_worker(ctx, worker_id, "drain")


@workers_app.command("disable")
@_fail_on_errors
def workers_disable(ctx: typer.Context, worker_id: str = typer.Argument(..., metavar="ID")):
    """Give back the tile in hand at once and claim nothing until enabled."""
    _control_worker(ctx, worker_id, "disable")


@workers_app.command("enable")
@_fail_on_errors
def workers_enable(ctx: typer.Context, worker_id: str = typer.Argument(..., metavar="ID")):
    """Undo drain or disable."""
    _control_worker(ctx, worker_id, "enable")


@workers_app.command("remove")
@_fail_on_errors
def workers_remove(ctx: typer.Context, worker_id: str = typer.Argument(..., metavar="ID")):
    """Forget an offline worker (offline ones are forgotten after worker_forget_seconds anyway)."""
    _control_worker(ctx, worker_id, "remove")


def _worker_task(w: dict) -> str:
    """What a worker is busy with, as the workers table shows it: ``tile 12``, ``photons 3`` or blank."""
    if w.get("tile") is not None:
        return f"tile {w['tile']}"
    if w.get("photon_task") is not None:
        return f"photons {w['photon_task']}"
    return ""


def _start_farm(farm, what: str) -> None:
    """Start a local farm, or say why it did not start and exit 3 (Ctrl-C still stops at once)."""
    try:
        farm.start()
    except KeyboardInterrupt:
        raise
    except Exception as e:
        console.print(f"[red]{what} did not start:[/] {e}", highlight=False)
        raise typer.Exit(EXIT_UNREACHABLE) from None


# -- farm processes -------------------------------------------------------------------------
@app.command()
def serve(
    ctx: typer.Context,
    host: str | None = typer.Option(None, "--host", envvar="CLFARM_HOST", show_default=_default("host"), help="address to listen on"),
    port: int | None = typer.Option(None, "--port", envvar="CLFARM_PORT", show_default=_default("port"), help="port to listen on"),
    fd: int | None = typer.Option(None, "--fd", hidden=True, help="serve on this inherited listening socket (clfarm up passes one)"),
):
    """Run the API (needs CLFARM_REDIS_URL, and CLFARM_REDIS_PASSWORD unless the URL has it, and a storage directory, CLFARM_DATA)."""
    from .api.server import serve as serve_api

    os.umask(0o077)  # the storage directory is the farm's only: files 0600, folders 0700
    settings = _settings(ctx, host=host, port=port)
    if not settings.redis_url:
        console.print("[red]clfarm serve needs a Redis[/]: set CLFARM_REDIS_URL (or run `clfarm up`)")
        raise typer.Exit(EXIT_UNREACHABLE) from None
    _storage_or_exit(settings.data)
    serve_api(settings, fd)


def _storage_or_exit(data: Path) -> None:
    """The storage directory made (the API makes it too: a path that cannot be one was a traceback in
    uvicorn's start-up, exit 3), or exit 2 naming CLFARM_DATA."""
    from .storage import Storage

    try:
        Storage(data).ensure()
    except OSError as e:
        console.print(f"[red]CLFARM_DATA / --data {data}: cannot be the storage directory[/]: {e}", highlight=False)
        raise typer.Exit(EXIT_BAD_INPUT) from None


@app.command()
def worker(
    ctx: typer.Context,
    tags: str | None = typer.Option(
        None, "--tags", envvar="CLFARM_WORKER_TAGS", help="its tags, comma-separated (big-mem,avx512): jobs that require tags need them all"
    ),
):
    """Run a worker (needs CLFARM_REDIS_URL, CLFARM_REDIS_PASSWORD unless the URL has it, and CLFARM_URL; waits for both with backoff).

    CLFARM_WORKER_TOKEN is its token, CLFARM_WORKER_ID its name, CLFARM_ASSET_CACHE_DIR its asset cache.
    """
    from worker.loop import run

    from .worker_tags import parse_tags, tags_text

    try:
        tags = tags_text(parse_tags(tags, "--tags"))
    except ValueError as e:
        console.print(f"[red]{e}[/]", highlight=False)
        raise typer.Exit(EXIT_BAD_INPUT) from None
    os.umask(0o077)  # its asset cache is the farm's only
    run(_settings(ctx, worker_tags=tags))


@contextlib.contextmanager
def _signals_stop() -> Iterator[None]:
    """SIGTERM and SIGHUP stop the block as Ctrl-C does (KeyboardInterrupt), so its ``finally`` runs."""

    def interrupt(signum, frame):
        raise KeyboardInterrupt(signal.Signals(signum).name)

    previous = {sig: signal.signal(sig, interrupt) for sig in (signal.SIGTERM, signal.SIGHUP)}
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


@contextlib.contextmanager
def _signals_ignored() -> Iterator[None]:
    """While a farm stops: a second Ctrl-C or SIGTERM must not cut the stop short (and leave Redis running)."""
    previous = {sig: signal.signal(sig, signal.SIG_IGN) for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)}
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _stop_farm(farm) -> None:
    with _signals_ignored():
        farm.stop()


@app.command()
def up(
    ctx: typer.Context,
    n_workers: int | None = typer.Option(
        None,
        "--workers",
        "-w",
        min=0,
        max=MAX_LOCAL_WORKERS,
        envvar="CLFARM_WORKERS",
        show_default=_default("workers"),
        help="worker processes",
    ),
    port: int | None = typer.Option(None, "--port", envvar="CLFARM_PORT", show_default=_default("port"), help="API port"),
):
    """The whole farm here: Redis (private, on a unix socket, with a password, unless CLFARM_REDIS_URL), the API and N workers.

    Ctrl-C, SIGTERM or SIGHUP stops all of it; a port already taken is an error before anything starts.
    """
    from .localfarm import LocalFarm

    os.umask(0o077)  # the data directory, logs and Redis files are the farm's only
    settings = _settings(ctx)
    configure_logging(settings)  # the launcher's own records (its supervisor); the children configure theirs
    farm = LocalFarm(settings, workers=settings.workers if n_workers is None else n_workers, port=port or settings.port)
    code = 0
    try:
        with _signals_stop():
            _start_farm(farm, "the farm")
            if farm.redis is not None and farm.redis.took_over:
                console.print(f"[yellow]{farm.redis.took_over}[/]", highlight=False)
            console.print(
                f"farm up: API {farm.url}  Redis {without_password(farm.redis_url)}  {len(farm.workers)} worker(s)  data {farm.data}",
                highlight=False,
            )
            console.print(f"  export CLFARM_URL={farm.url}    logs in {farm.logs}    Ctrl-C stops everything")
            console.print(f"  dashboard {farm.url}/" + ("  (sign in with the client token, CLFARM_TOKEN)" if settings.token else ""))
            farm.start_supervisor(
                on_restart=lambda i, code: console.print(
                    f"[yellow]worker {i} exited with {code}; restarted it[/] (see {farm.logs / f'worker{i}.log'})", highlight=False
                ),
                on_redis_restart=lambda code: console.print(f"[yellow]Redis exited with {code}; restarted it[/]", highlight=False),
            )
            api_started = time.monotonic()
            while True:
                time.sleep(0.5)
                if farm.api is not None and farm.api.poll() is not None:
                    died = farm.api.returncode
                    # Started again (the jobs are in Redis: nothing is lost; kill -9 used to stop the whole farm),
                    # unless it died right after it was ready (one that cannot run, and says why: no restart loop).
                    if died != 0 and time.monotonic() - api_started > API_RESTART_AFTER_S:
                        log = farm.logs / "api.log"
                        console.print(f"[yellow]the API exited with {died}; restarting it[/] (see {log})", highlight=False)
                        try:
                            farm.start_api()
                            api_started = time.monotonic()
                            continue
                        except (RuntimeError, OSError) as e:
                            console.print(f"[red]the API did not start again[/]: {e}", markup=False, highlight=False)
                    console.print(f"[red]the API exited with {died}[/]; see {farm.logs / 'api.log'}:", highlight=False)
                    console.print(farm.log_tail("api"), markup=False, highlight=False)
                    code = EXIT_UNREACHABLE
                    break
    except KeyboardInterrupt as e:
        why = f" ({e.args[0]})" if e.args else ""
        console.print(f"stopping{why}: workers give back their tiles, then the API and Redis stop", highlight=False)
    finally:
        _stop_farm(farm)
    if code:
        raise typer.Exit(code)


# -- render -----------------------------------------------------------------------------
def _render_in_process(settings: Settings, scene, output: Path, preview: Path | None, head_start) -> None:
    """``scene``: the validated Scene, its named files checked; ``head_start``: the `_InProcessHeadStart`
    that `_render` started before validating it."""
    from worker.assets import mesh_files

    assets = head_start.assets
    assert assets is not None  # (_render read the document first)
    # the guessed meshes the scene names load on (more start only now: a guess missed them), others are let go
    assets.keep_prefetched(mesh_files(scene))
    assets.prefetch_meshes(mesh_files(scene))
    with startup_gc.paused():
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

        from worker.bvh_sharing import DirectoryBvhShare
        from worker.render import render_frame

        from . import __version__
        from .imaging.exr import write_frame
        from .imaging.preview import write_png
        from .output_files import OutputPathError, give_to_user
        from .scene import tile_grid

    startup_timeline.mark("worker imported")
    # waited for here, after the worker's imports (the loads ran beside them; compile_scene would wait for them
    # next), so that what the readers left out is told before the progress bar starts
    _show_mesh_warnings(scene, assets.prefetched_warnings(mesh_files(scene)))
    total = len(tile_grid(scene.film))
    with Progress(
        TextColumn("[bold]rendering"), BarColumn(), MofNCompleteColumn(), TextColumn("tiles"), TimeElapsedColumn(), console=console
    ) as bar:
        task = bar.add_task("render", total=total)
        # Rendering the same geometry again (a new camera, more samples) reuses its BVH (docs/prepared-scenes.md).
        share = DirectoryBvhShare(settings.prepared_cache_dir, settings.prepared_cache_bytes) if settings.share_prepared else None
        # the process's device, its programs loaded from their binaries where stored (worker/program_binaries.py),
        # opened on a thread since the command began (worker/device_preload.py)
        device = head_start.device_preload.device()
        startup_timeline.mark("device open")
        writer = _ImageWriterImport()

        def progress(done: int, n: int) -> None:
            if done in (1, n):
                startup_timeline.mark(f"tile {done}/{n} added")
            bar.update(task, completed=done, total=n)
            writer.start()

        image, seconds = render_frame(scene, assets, device=device, progress=progress, bvh_share=share)
        device.binaries.remember_used()  # what the next render preloads
        startup_timeline.mark("frame assembled")
    try:  # (both checked before the render: what fails here is the disk itself, e.g. full)
        write_frame(output, image, scene, seconds, __version__)  # with film.denoise, the denoised layer too
        give_to_user(output)
        if preview:
            write_png(preview, image)
            give_to_user(preview)
        startup_timeline.mark("image written")
    except OSError as e:
        raise OutputPathError(f"the rendered image could not be written ({e.strerror or e})") from None
    console.print(f"wrote {output}" + (f" and {preview}" if preview else "") + f" in {seconds:.2f} s", highlight=False)
    _exit_at_once.armed = True


def _show_mesh_warnings(scene, notes: dict) -> None:
    """What the mesh files' readers left out (``notes``: `AssetSource.prefetched_warnings`), on stderr
    before the render, once per file, naming the first shape that names it: what ``submit`` prints
    from the farm's checks (service/asset_checks.py), there per shape."""
    shown: set = set()
    for i, shape in enumerate(scene.shapes):
        key = (getattr(shape, "file", None), getattr(shape, "asset", None), getattr(shape, "format", None))
        if key in notes and key not in shown:
            shown.add(key)
            for note in notes[key]:
                console.print(f"[yellow]warning:[/] {escape(f'shapes[{i}].file ({key[0]}): {note}')}", highlight=False)


def _show_job_warnings(res: dict) -> None:
    """The warnings the farm gave a submitted scene (what its mesh readers left out, naming the shape)."""
    for w in res.get("warnings") or []:
        console.print(f"[yellow]warning:[/] {escape(w)}", highlight=False)  # (a file's text may hold [ ])


class _InProcessHeadStart:
    """What ``render --in-process`` starts before the scene is validated (~0.1 s of schema build and
    checks on the main thread, the worker's imports after it): the device and the last render's
    programs on a thread (worker/device_preload.py), and, once the scene document is read, the
    mesh files it names loading on another (`AssetSource.prefetch_meshes`, confined to the scene's
    folder as the render is) and the kernel sources its programs need expanded on a third
    (worker/device_preload.py: `warm_kernel_sources`). A scene that fails validation only wasted them."""

    def __init__(self) -> None:
        # (its threads import nothing of clfarm's: worker/device_preload.py's docstring)
        from worker.device_preload import DevicePreload

        self.device_preload = DevicePreload()
        # a worker.assets.AssetSource (the control plane imports the worker lazily only: tests/test_layering.py)
        self.assets: Any = None

    def begin_with(self, data, folder: Path, allow_outside: bool) -> None:
        """Start on the scene document ``data`` (not validated yet) of a scene file in ``folder``."""
        from worker.assets import AssetSource, mesh_files_of_document

        self.assets = assets = AssetSource(base_dir=folder, confine=not allow_outside)
        assets.prefetch_meshes(mesh_files_of_document(data))
        startup_timeline.mark("mesh prefetch started")
        integrator = data.get("integrator") if isinstance(data, dict) else None
        kind = integrator.get("type") if isinstance(integrator, dict) else None
        import threading

        from worker.device_preload import warm_kernel_sources

        threading.Thread(target=warm_kernel_sources, args=(str(kind),), daemon=True, name="clfarm-kernel-sources").start()


class _ImageWriterImport:
    """OpenImageIO imported on a thread of its own once the first tile is done (`start`), while
    the lanes render the rest: ~30 ms of a warm render's start-up otherwise spent after the last
    tile, on the critical path, before the EXR can be written (service/imaging/exr.py imports it
    where it writes; an import still running then is waited for by Python's import lock)."""

    started = False

    def start(self) -> None:
        if not self.started:
            import importlib
            import threading

            self.started = True
            threading.Thread(target=importlib.import_module, args=("OpenImageIO",), daemon=True, name="clfarm-oiio-import").start()


def _render_on_farm(
    settings: Settings, url: str, scene_path: Path, data: dict, output: Path, preview: Path | None, allow_outside: bool
) -> int:
    from .client import FarmClient, prepare_scene

    with FarmClient(url, settings.token) as client:
        farm_scene = prepare_scene(data, scene_path.parent, client, settings.limits, allow_outside=allow_outside)
        res = client.submit(farm_scene)
        _show_job_warnings(res)
        job = _watch(client, res["id"])
        code = _report_end(job)
        if code == 0:
            client.fetch_image(res["id"], output)
            if preview:
                client.fetch_preview(res["id"], preview)
            pngs = f" and {preview}" if preview else ""
            console.print(f"wrote {output}{pngs} (job {res['id']}, {job.get('render_seconds') or 0:.2f} s on the farm)", highlight=False)
        return code


@app.command()
@_fail_on_errors
def render(
    ctx: typer.Context,
    scene: Path = typer.Argument(..., help="a clfarm scene JSON, or a .gltf/.glb/.xml/.obj to import first"),
    output: Path = typer.Option(..., "-o", "--output", help="the EXR to write"),
    spp: int | None = typer.Option(None, "--spp", min=1, metavar="N", help="override the samples per pixel (>= 1)"),
    preview: Path | None = typer.Option(None, "--preview", help="also write a PNG preview"),
    frame: int | None = typer.Option(None, "--frame", help="render this frame of the scene's animation as a still"),
    in_process: bool = typer.Option(False, "--in-process", help="render in this process, without a farm"),
    n_workers: int = typer.Option(1, "--workers", min=1, max=MAX_LOCAL_WORKERS, metavar="N", help="workers of the temporary farm (>= 1)"),
    allow_outside: bool = typer.Option(False, "--allow-outside-files", help=_ALLOW_OUTSIDE_HELP),
    resolution: str | None = _RESOLUTION,
    camera: str | None = _CAMERA,
    integrator: str | None = _INTEGRATOR,
    defines: list[str] | None = _DEFINES,
    fps: float = _FPS,
):
    """Render a scene to an EXR (a .gltf/.glb/.xml/.obj is imported first): through the configured farm, or a temporary local one."""
    settings = _settings(ctx)
    _refuse_import_options(ctx, scene)
    if scene.suffix.lower() == ".json" and not (camera or integrator or defines):
        # a clfarm scene without import options: the importers (glTF, Mitsuba; ~a third of
        # the CLI's start-up imports) have nothing to do, so they are not imported
        _render(settings, scene, output, spp, preview, in_process, n_workers, frame, allow_outside, resolution)
        return
    from .importers.cli_commands import importable, options_of

    with importable(scene, options_of(spp, resolution, camera, integrator, defines, fps), settings.limits) as imported:
        _render(settings, imported, output, spp, preview, in_process, n_workers, frame, allow_outside)


def _first_of_a_sequence(data: object) -> tuple[int, int, str] | None:
    """(first frame, frame count, "start-end[xstep]") of a scene document's ``animation`` of more than one frame, read
    from the document as written (before its validation, so that `--frame`'s path renders it); None for a still, or an
    animation the validation will refuse (it names the field then)."""
    anim = data.get("animation") if isinstance(data, dict) else None
    if not isinstance(anim, dict):
        return None
    start, end, step = anim.get("start", 1), anim.get("end", 1), anim.get("step", 1)
    if not all(type(v) is int for v in (start, end, step)) or step < 1 or end <= start:
        return None
    count = (end - start) // step + 1
    return (start, count, f"{start}-{end}" + (f"x{step}" if step != 1 else "")) if count > 1 else None


def _render(
    settings: Settings,
    scene: Path,
    output: Path,
    spp: int | None,
    preview: Path | None,
    in_process: bool,
    n_workers: int,
    frame: int | None,
    allow_outside: bool,
    resolution: str | None = None,
) -> None:
    from .output_files import check_writable
    from .scene_files import apply_overrides, check_named_files, load_scene_file

    data = apply_overrides(load_scene_file(scene), spp, resolution)  # (an import's --resolution: set by its importer)
    startup_timeline.mark("scene file read")
    # the device opens and the last render's programs build from here, while the scene is checked; the
    # scene models (service.scene: ~0.07 s of imports, the GIL held) are imported only after the head
    # start's threads have started, so that PoCL's builds and the mesh files' parse run beside them
    # (the collector paused meanwhile: what these imports and the validator build lives as long as the process)
    if frame is None and (first := _first_of_a_sequence(data)) is not None:
        # `render` makes one image: of an animation (a turntable, an imported glTF's clip), its first frame, as the
        # sequence renders it (before: in process the seed as written, not the sequence's frame 1; through a farm the
        # whole sequence, and then -o refused); said on stderr with how to render another or all of them
        frame, (count, frames) = first[0], first[1:]
        console.print(
            f"{scene} is an animation of {count} frames ({frames}): rendering frame {frame} (another: --frame K; the "
            f"sequence: `clfarm submit {scene}` and `clfarm fetch JOB -o 'out/shot.####.exr'`)",
            markup=False,
            highlight=False,
        )
    with startup_gc.paused():
        head_start = _InProcessHeadStart() if in_process else None
        if frame is not None:  # frame K as a still scene (validated; without --frame the document is one); every path below renders stills
            from .scene import SceneError
            from .scene.frame_document import frame_document

            try:
                data = frame_document(data, frame, settings.limits)
            except SceneError as e:  # (the option's value, not the scene: "frame: 9 is outside ..." read as the scene's field)
                raise SceneError([f"--{m}" if m.startswith("frame: ") else m for m in e.messages]) from None
        if head_start is not None:
            head_start.begin_with(data, scene.parent, allow_outside)
        from .scene import validate_scene

        # A bad scene, or a file it names that is missing or outside its folder, fails here, before any farm starts.
        validated = validate_scene(data, settings.limits)
    startup_timeline.mark("scene validated")
    check_named_files(validated, scene.parent, allow_outside=allow_outside)
    # and the files it writes, before a render that could take minutes is lost at its end
    # a farm's files are downloaded as they are (EXR, PNG); in process any format OpenImageIO writes
    check_writable("-o", output, image="frame", fetched=not in_process)
    if preview:
        check_writable("--preview", preview, image="preview", fetched=not in_process)
    if in_process:
        _render_in_process(settings, validated, output, preview, head_start)
        return
    if settings.url:
        raise typer.Exit(_render_on_farm(settings, settings.url, scene, data, output, preview, allow_outside))
    from .localfarm import LocalFarm

    with tempfile.TemporaryDirectory(prefix="clfarm-") as tmp:
        # A private Redis always: a temporary farm must not hand its tiles to another farm's workers.
        configure_logging(settings)
        farm = LocalFarm(settings, workers=n_workers, data_dir=tmp, redis_url="")
        console.print("starting a temporary local farm (set CLFARM_URL to use a running one)")
        try:
            with _signals_stop():
                _start_farm(farm, "the temporary farm")
                farm.start_supervisor()
                code = _render_on_farm(settings, farm.url, scene, data, output, preview, allow_outside)
        finally:
            _stop_farm(farm)
        raise typer.Exit(code)


app.command(name="denoise")(denoise_command)  # clfarm denoise IN.exr -o OUT.exr (service/cli_denoise.py)


class _ExitAtOnce:
    """Set once ``render --in-process`` has written its image: the process then ends without the
    interpreter's teardown (freeing the scene's hundreds of MB, the device, every module: ~0.3 s
    of a 1.3M-triangle render's wall time), once the stores it started have written their files
    (the prepared BVH's, worker/bvh_sharing.py; the programs' binaries, worker/program_binaries.py)
    and the output streams are flushed. Ctrl-C during that wait ends it at once with 130 (the image is
    written; a store only saves the next render's work): the stores' temporary files are removed and
    none is renamed in place after (service/atomicfile.py: abandon_unfinished), so no half file is left."""

    armed = False

    def __call__(self, code: object) -> None:
        import sys
        import threading

        try:
            for t in threading.enumerate():
                if t.name.startswith(STORE_THREAD_PREFIXES):
                    t.join()
        except KeyboardInterrupt:
            import signal

            from .atomicfile import abandon_unfinished

            signal.signal(signal.SIGINT, signal.SIG_IGN)  # (a second Ctrl-C does not interrupt the clean-up)
            abandon_unfinished()
            code = EXIT_INTERRUPTED
        startup_timeline.report()
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code if isinstance(code, int) else 0 if code is None else 1)


_exit_at_once = _ExitAtOnce()
# the threads that store what a render made for the next one: the prepared BVH's (worker.bvh_sharing.STORE_THREAD)
# and the programs' binaries (worker.program_binaries.STORE_THREAD); not imported: the farm commands never load the worker
STORE_THREAD_PREFIXES = ("clfarm-bvh-store", "clfarm-program-store")


def main() -> None:
    """The `clfarm` entry point (`app` is what tests invoke in-process: it never exits early)."""
    try:
        app()
    except SystemExit as e:
        if _exit_at_once.armed:
            _exit_at_once(e.code)
        raise


startup_gc.resume()  # (the start-up's objects frozen, the collector back on)

if __name__ == "__main__":
    main()
