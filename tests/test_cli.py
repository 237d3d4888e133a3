"""The clfarm CLI as a user runs it, against real farms.

Process behaviour (the temporary farm of `clfarm render`, `clfarm up` and Ctrl-C) runs the real
command as a subprocess; the CLI's own logic (arguments, messages, exit codes, the client
commands) runs in this process (tests/inprocess_cli.py), which spares a Python start-up per command.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import httpx
import pytest
from farm_fixtures import REPO, assert_same_image, render_in_process, shared_farm, slow_spp, tiny_scene  # noqa: F401
from inprocess_cli import clfarm_in_process

from service.localfarm import free_port, python_env

TRI_OBJ = "v -0.5 0.2 0.8\nv 0.5 0.2 0.8\nv 0 1.2 0.8\nf 1 2 3\n"


def clean_env(**extra) -> dict:
    env = {k: v for k, v in os.environ.items() if not k.startswith("CLFARM_")}
    return python_env({**{k: v for k, v in env.items() if k != "PYTHONPATH"}, **extra})


def clfarm(*args, env=None, timeout=120, **kw) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "service.cli", *map(str, args)],
        env=env or clean_env(),
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=kw.get("cwd", REPO),
    )


def write_texture(path) -> None:
    import numpy as np
    import OpenImageIO as oiio

    out = oiio.ImageOutput.create(str(path))
    out.open(str(path), oiio.ImageSpec(4, 4, 3, oiio.UINT8))
    out.write_image(np.arange(48, dtype=np.uint8).reshape(4, 4, 3) * 5)
    out.close()


@pytest.fixture
def scene_file(tmp_path):
    """A scene that names a mesh file and a texture image by path (the CLI uploads both)."""
    scene = tiny_scene(width=32, height=32, spp=8, seed=9)
    scene["shapes"].append({"type": "mesh", "file": "meshes/tri.obj", "material": "red"})
    scene["shapes"][1]["material"] = {"type": "diffuse", "reflectance": {"type": "image", "file": "textures/floor.png", "scale": [4, 4]}}
    scene["materials"]["red"] = {"type": "diffuse", "reflectance": {"type": "checkerboard", "checks": [8, 4]}}
    (tmp_path / "meshes").mkdir()
    (tmp_path / "meshes" / "tri.obj").write_text(TRI_OBJ)
    (tmp_path / "textures").mkdir()
    write_texture(tmp_path / "textures" / "floor.png")
    path = tmp_path / "scene.json"
    path.write_text(json.dumps(scene))
    return path


def reference(scene_path):
    from service.scene import validate_scene
    from worker.assets import AssetSource
    from worker.render import render_frame

    return render_frame(validate_scene(scene_path.read_text()), AssetSource(base_dir=scene_path.parent))[0]


def test_render_with_nothing_running_uses_a_temporary_farm(scene_file, tmp_path):
    out, png = tmp_path / "out.exr", tmp_path / "out.png"
    r = clfarm("render", scene_file, "-o", out, "--preview", png)
    assert r.returncode == 0, r.stderr
    assert "temporary local farm" in r.stderr
    assert png.read_bytes().startswith(b"\x89PNG")
    assert_same_image(out, reference(scene_file))


def test_render_in_process(scene_file, tmp_path):
    out = tmp_path / "out.exr"
    cache = tmp_path / "bvh-cache"
    env = {"CLFARM_PREPARED_CACHE_DIR": str(cache)}
    r = clfarm_in_process("render", scene_file, "-o", out, "--in-process", "--spp", 8, env=env)
    assert r.exit_code == 0, r.stderr
    assert_same_image(out, reference(scene_file))
    # The BVH it built is kept: rendering the scene again fetches (and refreshes) it, same image.
    (blob,) = cache.iterdir()
    stamp = blob.stat().st_mtime_ns
    time.sleep(0.02)
    again = tmp_path / "again.exr"
    r = clfarm_in_process("render", scene_file, "-o", again, "--in-process", "--spp", 8, env=env)
    assert r.exit_code == 0, r.stderr
    assert [p.name for p in cache.iterdir()] == [blob.name] and blob.stat().st_mtime_ns > stamp
    assert_same_image(again, reference(scene_file))


def test_render_in_process_ends_without_the_teardown_once_its_files_are_written(scene_file, tmp_path):
    """`clfarm render --in-process` (service/cli.py main) exits without the interpreter's
    teardown (no atexit handler runs) once the EXR is written and the prepared BVH it built is
    stored; any other command ends as usual."""
    from service import cli
    from worker import bvh_sharing, program_binaries

    assert cli.STORE_THREAD_PREFIXES == (bvh_sharing.STORE_THREAD, program_binaries.STORE_THREAD)
    out, cache = tmp_path / "out.exr", tmp_path / "bvh-cache"
    code = (
        "import atexit, sys\n"
        "atexit.register(lambda: print('teardown ran', file=sys.stderr))\n"
        "from service.cli import main\n"
        "sys.argv = ['clfarm', *sys.argv[1:]]\n"
        "main()\n"
    )
    env = clean_env(CLFARM_PREPARED_CACHE_DIR=str(cache))
    run = [sys.executable, "-c", code, "render", str(scene_file), "-o", str(out), "--in-process", "--spp", "8"]
    r = subprocess.run(run, env=env, capture_output=True, text=True, timeout=300, cwd=REPO)
    assert r.returncode == 0, r.stderr
    assert "wrote" in r.stderr and "teardown ran" not in r.stderr
    assert "timeline" not in r.stderr  # (only with CLFARM_TIMELINE)
    assert_same_image(out, reference(scene_file))
    assert len(list(cache.iterdir())) == 1  # the BVH it built, stored before the exit
    other = subprocess.run([sys.executable, "-c", code, "--version"], env=env, capture_output=True, text=True, timeout=120, cwd=REPO)
    assert other.returncode == 0 and "teardown ran" in other.stderr


def test_render_in_process_prints_its_timeline_with_clfarm_timeline(scene_file, tmp_path):
    """With CLFARM_TIMELINE=1, `clfarm render --in-process` prints its phases when it ends
    (service/startup_timeline.py), in time order, each with its thread's CPU-s: the head start's threads among them (the device
    opened on its thread, the mesh file loading before the scene is validated), and the image
    is the same."""
    out = tmp_path / "out.exr"
    env = clean_env(CLFARM_TIMELINE="1", CLFARM_PREPARED_CACHE_DIR=str(tmp_path / "bvh-cache"))
    r = clfarm("render", scene_file, "-o", out, "--in-process", "--spp", 8, env=env, timeout=300)
    assert r.returncode == 0, r.stderr
    assert_same_image(out, reference(scene_file))
    marks = []
    for line in r.stderr.splitlines():
        if line.startswith("timeline "):
            _, wall, _, _, cpu, _, own, _, _, thread, name = line.split(None, 10)
            assert 0 <= float(own) <= float(cpu) + 0.01, line  # (a thread's CPU-s are part of the process's)
            marks.append((float(wall), float(cpu), thread, name))
    names = [m[3] for m in marks]
    assert [m[0] for m in marks] == sorted(m[0] for m in marks) and names[0] == "cli: imports begin" and names[-1] == "exit"
    threads = {m[3]: m[2] for m in marks}
    assert threads["device preload: device open"] == "clfarm-device-open"
    assert threads["mesh meshes/tri.obj loaded"] == "clfarm-mesh-prefetch"
    in_order = (("mesh prefetch started", "scene validated"), ("renderer ready", "tile 1/4 added"), ("tile 4/4 added", "image written"))
    for before, after in in_order:
        assert names.index(before) < names.index(after), (before, after)


STUCK_STORE = """
import sys, threading
from service.cli import STORE_THREAD_PREFIXES, _exit_at_once
from service.prepared_store import PreparedStore

store, started = PreparedStore(sys.argv[1], 1 << 30), threading.Event()


def write_half_and_hang():  # a BVH store that has written half its file when Ctrl-C comes
    with store._entry("ab" * 32) as f:
        f.write(b"half a prepared BVH")
        f.flush()
        started.set()
        threading.Event().wait(60)
        f.write(b" and the rest")


threading.Thread(target=write_half_and_hang, daemon=True, name=STORE_THREAD_PREFIXES[0]).start()
started.wait()
print("waiting", flush=True)
_exit_at_once(0)
"""


def test_ctrl_c_while_the_render_waits_for_its_stores_exits_130_at_once_leaving_no_half_file(tmp_path):
    """Ctrl-C while `clfarm render --in-process` waits at its exit for a store thread (service/cli.py
    _ExitAtOnce): it ends at once with 130, the store's temporary file removed and nothing in place of
    the entry (the store, service/prepared_store.py, writes through a temporary file, atomically)."""
    cache = tmp_path / "cache"
    p = subprocess.Popen([sys.executable, "-c", STUCK_STORE, str(cache)], cwd=REPO, env=clean_env(), stdout=subprocess.PIPE, text=True)
    try:
        assert p.stdout is not None and p.stdout.readline().strip() == "waiting"
        assert len([f for f in cache.iterdir() if f.name.startswith(".")]) == 1  # the half file, being written
        time.sleep(0.2)  # (in the join)
        p.send_signal(signal.SIGINT)
        assert p.wait(timeout=30) == 130  # (the store would hang 60 s: a wait past 30 s is the bug)
    finally:
        p.kill()
    assert list(cache.iterdir()) == []


def test_a_bad_scene_prints_the_field_and_exits_2_without_a_traceback(tmp_path):
    scene = tiny_scene()
    scene["shapes"][0]["material"] = {"type": "dielectric", "ior": 0.9}
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(scene))
    r = clfarm_in_process("render", path, "-o", tmp_path / "x.exr")  # it raises on a traceback
    assert r.exit_code == 2
    assert "shapes[0].material.ior: must be > 1" in r.stderr
    assert "Traceback" not in r.stderr + r.stdout
    assert not (tmp_path / "x.exr").exists()
    missing = clfarm_in_process("render", tmp_path / "nope.json", "-o", tmp_path / "x.exr")
    assert missing.exit_code == 2 and "Traceback" not in missing.stderr


def test_a_file_the_scene_names_that_is_missing_or_unreadable_is_named(tmp_path):
    scene = tiny_scene()
    scene["shapes"][1]["material"] = {"type": "diffuse", "reflectance": {"type": "image", "file": "floor.png"}}
    path = tmp_path / "scene.json"
    path.write_text(json.dumps(scene))
    r = clfarm_in_process("render", path, "-o", tmp_path / "x.exr", "--in-process")
    assert r.exit_code == 2 and "Traceback" not in r.stderr + r.stdout
    assert "shapes[1].material.reflectance.file: cannot read" in " ".join(r.stderr.split()), r.stderr
    (tmp_path / "floor.png").write_bytes(b"not a png")
    r = clfarm_in_process("render", path, "-o", tmp_path / "x.exr", "--in-process")
    assert r.exit_code == 2 and "Traceback" not in r.stderr + r.stdout
    assert "not a readable image" in r.stderr, r.stderr
    assert not (tmp_path / "x.exr").exists()


def test_an_output_that_cannot_be_written_is_named_before_the_render(scene_file, tmp_path):
    """-o or --preview in a "folder" that is a file, or a folder itself: exit 2 naming the option, before any render
    (no farm started, no tile rendered; in-process or not), no traceback."""
    blocker = tmp_path / "a-file"
    blocker.write_text("x")
    cases = [
        (("-o", blocker / "x.exr"), "-o", "is not a folder"),
        (("-o", tmp_path / "out.exr", "--preview", blocker / "p.png"), "--preview", "is not a folder"),
        (("-o", tmp_path), "-o", "is a folder"),
        # a name no writer takes, or one that cannot hold float channels, failed only after the render (image lost)
        (("-o", tmp_path / "out.png"), "-o", "png cannot hold the frame's float channels"),
        (("-o", tmp_path / "out"), "-o", "no image format is known by that file name"),
        (("-o", tmp_path / "out.exr", "--preview", tmp_path / "p"), "--preview", "no image format is known"),
    ]
    for args, option, why in cases:
        for mode in (("--in-process",), ()):
            r = clfarm_in_process("render", scene_file, *args, *mode)
            text = " ".join(r.stderr.split())
            assert r.exit_code == 2, (args, mode, r.stderr)
            assert text.startswith(f"{option} ") and why in text and "Traceback" not in r.stderr + r.stdout, text
            assert "rendering" not in r.stdout + r.stderr and "temporary local farm" not in r.stdout + r.stderr
    assert not (tmp_path / "out.exr").exists()


def test_a_download_into_a_file_named_for_another_format_is_refused_before_it(scene_file, tmp_path):
    """The farm's EXR and PNG are written as they come: ``fetch -o x.png`` wrote EXR bytes into a .png. Exit 2
    naming the option before the farm is asked anything (its URL here answers nothing), as render on a farm."""
    nowhere = {"CLFARM_URL": f"http://127.0.0.1:{free_port()}"}
    cases = [
        (("fetch", "abc123", "-o", tmp_path / "x.png"), "-o", "the farm sends the frame as OpenEXR"),
        (("fetch", "abc123", "-o", tmp_path / "shot.####.tif"), "-o", "name the file *.exr"),
        (("fetch", "abc123", "-o", tmp_path / "x.exr", "--preview", tmp_path / "p.jpg"), "--preview", "the preview as PNG"),
        (("render", scene_file, "-o", tmp_path / "x.tif"), "-o", "the farm sends the frame as OpenEXR"),
        (("render", scene_file, "-o", tmp_path / "x.exr", "--preview", tmp_path / "p.jpg"), "--preview", "name the file *.png"),
    ]
    for args, option, why in cases:
        r = clfarm_in_process(*args, env=nowhere)
        text = " ".join(r.stderr.split())
        assert r.exit_code == 2, (args, r.stdout, r.stderr)
        assert text.startswith(f"{option} ") and why in text and "Traceback" not in r.stderr + r.stdout, text
    assert not list(tmp_path.glob("x.*")) and not list(tmp_path.glob("p.*"))


def test_client_commands_against_a_running_farm(shared_farm, scene_file, tmp_path):
    env = {"CLFARM_URL": shared_farm.url}

    def cli(*args):
        return clfarm_in_process(*args, env=env)

    sub = cli("submit", scene_file, "--priority", 70, "--wait")
    assert sub.exit_code == 0, sub.stderr
    jid = sub.stdout.strip().splitlines()[0]
    st = cli("status", jid)
    assert st.exit_code == 0 and "done" in st.stdout and "tiles 4/4" in st.stdout
    listing = cli("status", "--json")
    assert jid in [j["id"] for j in json.loads(listing.stdout)["jobs"]]
    out = tmp_path / "fetched.exr"
    assert cli("fetch", jid, "-o", out).exit_code == 0
    assert_same_image(out, reference(scene_file))
    workers = cli("workers", "--json")
    assert len([w for w in json.loads(workers.stdout) if w["alive"]]) == 2
    again = cli("submit", scene_file, "--client-token", "cli-1").stdout.strip()
    assert cli("submit", scene_file, "--client-token", "cli-1").stdout.strip() == again
    slow = tmp_path / "slow.json"
    slow.write_text(json.dumps(tiny_scene(width=64, height=64, spp=slow_spp(4.0))))
    sid = cli("submit", slow).stdout.strip()
    c = cli("cancel", sid)
    assert c.exit_code == 0 and "cancelled" in c.stdout
    assert cli("cancel", sid).exit_code == 2, "a second cancel is a conflict"
    w = cli("watch", sid)
    assert w.exit_code == 1 and "cancelled" in w.stderr
    rt = cli("retry", sid)
    assert rt.exit_code == 0 and ("queued" in rt.stdout or "running" in rt.stdout)
    cli("cancel", sid)
    assert cli("status", "ffffffffffff").exit_code == 2


def test_no_farm_configured_is_a_clear_error():
    r = clfarm_in_process("status")
    assert r.exit_code == 3 and "CLFARM_URL" in r.stderr


def test_an_unreachable_farm_is_a_clear_error():
    """The farm client's errors are told apart where its modules are loaded (service/cli.py)."""
    r = clfarm_in_process("--url", f"http://127.0.0.1:{free_port()}", "status", "ffffffffffff")
    assert r.exit_code == 3 and "cannot reach the farm" in r.stderr


# What `render --in-process` of a clfarm JSON scene must not import: the farm client, the API,
# Redis, the importers and trimesh (the start-up a user waits for before the first sample).
FARM_MODULES = ("httpx", "fastapi", "redis", "trimesh", "service.client", "service.importers", "service.api")


def test_render_in_process_imports_no_farm_modules(scene_file, tmp_path):
    out = tmp_path / "out.exr"
    code = (
        "import sys\n"
        "from service.cli import app\n"
        f"sys.argv = ['clfarm', 'render', {str(scene_file)!r}, '-o', {str(out)!r}, '--in-process', '--spp', '1']\n"
        "try:\n    app()\nexcept SystemExit as e:\n    assert not e.code, e.code\n"
        f"print(sorted(m for m in sys.modules if m.split('.')[0] in {FARM_MODULES!r} or m in {FARM_MODULES!r}"
        " or any(m.startswith(f + '.') for f in " + repr(FARM_MODULES) + ")))\n"
    )
    env = clean_env(CLFARM_PREPARED_CACHE_DIR=str(tmp_path / "bvh-cache"))
    r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300, cwd=REPO)
    assert r.returncode == 0, r.stderr
    assert out.is_file() and r.stdout.strip().splitlines()[-1] == "[]"


def test_up_runs_the_farm_and_ctrl_c_stops_all_of_it(tmp_path, scene_file):
    port = free_port()
    proc = subprocess.Popen(
        [sys.executable, "-m", "service.cli", "--data", str(tmp_path / "data"), "up", "--workers", "1", "--port", str(port)],
        env=clean_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    url = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 60
        while True:
            try:
                if httpx.get(url + "/readyz").status_code == 200:
                    break
            except httpx.TransportError:
                pass
            assert proc.poll() is None and time.monotonic() < deadline, proc.stderr.read() if proc.poll() is not None else ""
            time.sleep(0.1)
        # The render itself in this process: what is tested here is `up`'s farm, which it uses.
        r = clfarm_in_process("render", scene_file, "-o", tmp_path / "up.exr", env={"CLFARM_URL": url})
        assert r.exit_code == 0, r.stderr
        assert "temporary" not in r.stderr, "a configured farm is used, not a temporary one"
        assert (tmp_path / "data" / "redis" / "appendonly.aof").exists() or (tmp_path / "data" / "redis" / "appendonlydir").exists()
    finally:
        proc.send_signal(signal.SIGINT)
        code = proc.wait(timeout=30)
    assert code == 0
    with pytest.raises(httpx.TransportError):
        httpx.get(url + "/healthz", timeout=2)
    from service.redis_server import PrivateRedis

    assert not PrivateRedis(tmp_path / "data").answering(), "the private Redis stopped too"


def test_help_shows_every_options_environment_variable_and_default():
    """Issue 10 §4: rich markup used to swallow the hand-written ``[env CLFARM_URL]`` and ``[default 8000]``."""
    from service.settings import Settings

    def help_text(*command: str) -> str:
        r = clfarm_in_process(*command, "--help")
        assert r.exit_code == 0, r.stderr
        return r.stdout

    top = " ".join(help_text().split())
    for var in ("CLFARM_URL", "CLFARM_REDIS_URL", "CLFARM_TOKEN", "CLFARM_DATA"):
        assert var in top, top
    assert str(Settings().data) in top, "the storage directory's default"
    assert "--version" in top
    serve = " ".join(help_text("serve").split())
    assert "CLFARM_HOST" in serve and "CLFARM_PORT" in serve and "127.0.0.1" in serve and "8000" in serve, serve
    assert "--fd" not in serve, "the socket hand-over is internal"
    up = " ".join(help_text("up").split())
    assert "CLFARM_WORKERS" in up and "CLFARM_PORT" in up and "default: (1)" in up.replace("[", "").replace("]", ""), up
    for command in ("submit", "render"):
        assert "--allow-outside-files" in help_text(command)


def test_every_option_has_help_and_the_frames_syntax_survives_rich_markup():
    """`clfarm submit --help` printed `--frames ... A-B, inclusive (e.g. 1-120x2)`: rich took the
    hand-written `[xS]` for a markup tag and dropped it; `clfarm workers --json` had no help at all."""
    import click
    import typer

    from service.cli import app

    def options_without_help(command: click.Command, path: str) -> list[str]:
        found = [f"{path} {p.opts[0]}" for p in command.params if isinstance(p, click.Option) and not p.help]
        for name, sub in getattr(command, "commands", {}).items():
            found += options_without_help(sub, f"{path} {name}")
        return found

    assert options_without_help(typer.main.get_command(app), "clfarm") == []
    submit = " ".join(clfarm_in_process("submit", "--help").stdout.split())
    assert "A, A-B or A-BxS (every S-th), inclusive (e.g. 1-120x2)" in submit, submit


def test_version_prints_the_package_version():
    from service import __version__

    r = clfarm_in_process("--version")
    assert r.exit_code == 0 and r.stdout.strip() == f"clfarm {__version__}"


@pytest.mark.parametrize(
    "env, message",
    [
        ({"CLFARM_MAX_UPLOAD_BYTES": "abc"}, "CLFARM_MAX_UPLOAD_BYTES: Input should be a valid integer"),
        ({"CLFARM_LIMIT_MAX_SPP": "abc"}, "CLFARM_LIMIT_MAX_SPP: 'abc' is not a whole number"),
        ({"CLFARM_LIMIT_MAX_SPP": "-5"}, "CLFARM_LIMIT_MAX_SPP: Input should be greater than or equal to 1"),
        ({"CLFARM_LIMITS": "{max_spp: 5"}, "CLFARM_LIMITS: '{max_spp: 5' is not JSON"),
    ],
)
def test_a_setting_that_does_not_parse_is_exit_2_naming_the_variable(env, message):
    """A bad CLFARM_* variable was a traceback (exit 1); a limit's was not even validated (-5 refused every scene)."""
    r = clfarm_in_process("status", env=env)
    assert r.exit_code == 2, r.output
    assert message in " ".join(r.output.split()), r.output


@pytest.mark.parametrize(
    "args", [("up", "--workers", 100000, "--port", 99999), ("render", "missing.json", "-o", "x.exr", "--workers", 1000)]
)
def test_a_local_farm_of_thousands_of_workers_is_refused_before_any_starts(args):
    """`up --workers 100000` forked worker processes until the machine ran out of memory. (Without the
    bound these runs still start nothing: a port past 65535 fails first, the scene file is missing.)"""
    r = clfarm_in_process(*args)
    assert r.exit_code == 2 and "less than or equal to 256" in " ".join(r.output.split()), r.output


def test_watch_of_a_sequence_ends_with_its_frames_preparation_line(shared_farm, tmp_path):
    """`clfarm watch` of a 3-frame sequence follows it to the end and then prints what preparing its frames cost
    the workers (the counts the job's record has: prepared in full, reused from the frame before); a still's
    watch prints no such line."""
    from test_farm_frames import camera_sequence

    env = {"CLFARM_URL": shared_farm.url}
    seq = shared_farm.client.submit(camera_sequence(width=32, height=16, spp=2, frames=3))["id"]
    w = clfarm_in_process("watch", seq, env=env)
    assert w.exit_code == 0, (w.stdout, w.stderr)
    job = shared_farm.client.job(seq, tiles=False)
    assert job["state"] == "done" and job["frames"] == 3 and job["frames_done"] == 3, job
    # every frame was made ready on a worker once at least: prepared in full, or from the frame before
    assert job["frames_prepared"] >= 1 and job["frames_prepared"] + job["frames_reused"] >= 3, job
    text = " ".join((w.stdout + w.stderr).split())
    line = (
        f"{seq} preparation: {job['frames_prepared']} prepared, {job['frames_reused']} reused from the frame before, "
        f"{job['prepare_seconds']:.2f} s in all"
    )
    assert text.count(line) == 1, text
    still = shared_farm.client.submit(tiny_scene(width=16, height=16, spp=2, seed=21))["id"]
    s = clfarm_in_process("watch", still, env=env)
    assert s.exit_code == 0, (s.stdout, s.stderr)
    assert "preparation:" not in s.stdout + s.stderr, s.stdout + s.stderr
