"""CLI inputs rounds 1-4 did not try (round 5): ids that are not one path segment, settings that
no HTTP request can carry, spp texts that look like numbers, a URL that is no clfarm API. Each is
exit 2 (or 3: no farm there) naming what is wrong, never a traceback, and never another request."""

from __future__ import annotations

import http.server
import json
import os
import threading

import pytest
from farm_fixtures import api_farm, tiny_scene  # noqa: F401
from inprocess_cli import clfarm_in_process


def said(result) -> str:
    return " ".join(result.output.split())


def test_an_id_with_dot_segments_stays_in_its_route(api_farm):
    """`clfarm workers remove ../jobs/ID` was DELETE /v1/workers/../jobs/ID, which the client
    normalised to DELETE /v1/jobs/ID: the job was deleted. `clfarm status ../..` was GET / (the
    dashboard's HTML) and a JSONDecodeError traceback."""
    jid = api_farm.client.submit(tiny_scene(name="kept"))["id"]
    env = {"CLFARM_URL": api_farm.url}
    removed = clfarm_in_process("workers", "remove", f"../jobs/{jid}", env=env)
    assert removed.exit_code == 2 and "not found" in said(removed).lower(), said(removed)
    assert api_farm.client.job(jid, tiles=False)["state"] == "queued"
    for bad in ("../..", "..", "a/b", f"{jid}/../{jid}"):
        r = clfarm_in_process("status", bad, env=env)
        assert r.exit_code == 2, (bad, said(r))
    api_farm.client.delete(jid)


@pytest.fixture
def not_an_api():
    """An HTTP server that answers every GET 200 with an HTML page (a URL that is no clfarm API)."""

    class Page(http.server.BaseHTTPRequestHandler):
        def do_GET(self):  # noqa: N802 (http.server's name)
            body = b"<html><body>hello</body></html>"
            self.send_response(200)
            self.send_header("Content-Type", "text/html")
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

        def log_message(self, *args):
            pass

    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Page)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    yield f"http://127.0.0.1:{server.server_address[1]}"
    server.shutdown()
    server.server_close()


def test_a_url_that_answers_with_no_json_is_named_not_a_traceback(not_an_api):
    r = clfarm_in_process("status", "abcdef", env={"CLFARM_URL": not_an_api})
    assert r.exit_code == 3, said(r)
    assert "text/html, not JSON: is it a clfarm API?" in said(r), said(r)


@pytest.mark.parametrize(
    "env, message",
    [
        ({"CLFARM_URL": "http://[::1"}, "CLFARM_URL: Value error, 'http://[::1' is not a URL"),
        ({"CLFARM_URL": "http://farm:99999"}, "CLFARM_URL: Value error, 'http://farm:99999' is not a URL: Port out of range"),
        ({"CLFARM_URL": "farm:8000"}, "is not an http:// or https:// URL with a host"),
        ({"CLFARM_URL": "http://127.0.0.1:8000", "CLFARM_TOKEN": "caf\u00e9"}, "CLFARM_TOKEN: Value error, must be printable ASCII"),
        ({"CLFARM_URL": "http://127.0.0.1:8000", "CLFARM_TOKEN": "a b"}, "CLFARM_TOKEN: Value error, must be printable ASCII"),
    ],
)
def test_a_url_or_token_no_request_can_carry_is_exit_2_naming_the_variable(env, message):
    """An unparsable CLFARM_URL (InvalidURL) or a token with a non-ASCII letter (UnicodeEncodeError in
    the header) was a traceback at the first request."""
    r = clfarm_in_process("status", "abcdef", env=env)
    assert r.exit_code == 2, said(r)
    assert message in said(r), said(r)


@pytest.mark.parametrize("spp", ["++4", "+\u00b2", "\u00b2", "4.0"])
def test_refine_spp_that_only_looks_like_a_number_is_exit_2_naming_it(spp):
    """str.isdigit took "++4" (after lstrip) and "²", then int() raised: a ValueError traceback."""
    r = clfarm_in_process("refine", "abcdef", "--spp", spp, env={"CLFARM_URL": "http://127.0.0.1:9"})
    assert r.exit_code == 2, said(r)
    assert f"--spp: must be +N (samples to add) or N (the new spp), not {spp!r}" in said(r), said(r)


def test_serve_on_a_storage_path_that_cannot_be_a_directory_is_exit_2_naming_it(tmp_path):
    """`clfarm serve` with CLFARM_DATA under a file (or in /proc) was a NotADirectoryError traceback in
    uvicorn's start-up and exit 3; now exit 2 naming the setting, before anything listens."""
    a_file = tmp_path / "a-file"
    a_file.write_text("not a folder")
    umask = os.umask(0o022)
    try:
        r = clfarm_in_process("serve", "--port", "0", env={"CLFARM_REDIS_URL": "redis://127.0.0.1:9", "CLFARM_DATA": str(a_file / "data")})
    finally:
        os.umask(umask)  # (serve sets the process's umask: this process is the test run's)
    assert r.exit_code == 2, said(r)
    assert "CLFARM_DATA / --data" in said(r) and "cannot be the storage directory" in said(r), said(r)
    assert "Not a directory" in said(r), said(r)


@pytest.mark.parametrize("command", ["import", "render", "submit"])
def test_an_import_integrator_other_than_path_or_photon_is_exit_2_naming_the_option(tmp_path, command):
    """`clfarm render scene.xml --integrator bdpt` went on to the scene's validation and said
    `integrator.rr_depth: is not a known field`, naming neither the option nor what it takes."""
    from gltf_builder import quad_builder

    scene = tmp_path / "quad.gltf"
    scene.write_text(json.dumps(quad_builder().doc([])))
    extra = {"import": ["-o", tmp_path / "out.json"], "render": ["-o", tmp_path / "out.exr", "--in-process"], "submit": []}[command]
    r = clfarm_in_process(command, scene, *extra, "--integrator", "bdpt", env={"CLFARM_URL": "http://127.0.0.1:9"})
    assert r.exit_code == 2, said(r)
    assert "--integrator: 'bdpt' is not one of path, photon" in said(r), said(r)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["quad.gltf"]


def test_logs_of_a_job_without_log_lines_says_so(api_farm):
    """`clfarm logs JOB` of a job nothing had failed in printed nothing at all, as `clfarm logs JOB
    --tile N` says `tile N of job J has not failed`; stdout stays the log's lines (none)."""
    jid = api_farm.client.submit(tiny_scene(name="quiet"))["id"]
    r = clfarm_in_process("logs", jid, env={"CLFARM_URL": api_farm.url})
    assert r.exit_code == 0 and r.stdout == "", said(r)
    assert f"job {jid} has no log: no worker failed or lost one of its tasks" in " ".join(r.stderr.split()), said(r)
    api_farm.client.delete(jid)


@pytest.mark.parametrize("command", ["render", "submit"])
@pytest.mark.parametrize(
    "options, named",
    [
        (["--camera", "main", "-D", "spp=4"], "--camera, -D"),
        (["--integrator", "photon"], "--integrator"),
        (["--fps", "30"], "--fps"),
    ],
)
def test_import_options_with_a_clfarm_scene_json_are_exit_2_naming_them(tmp_path, command, options, named):
    """`clfarm render mesh.json --camera main` rendered the scene's own camera: the import options were
    ignored without a word for a clfarm scene JSON (--resolution, ignored too then, sets its film now:
    tests/test_cli_day.py)."""
    scene = tmp_path / "tiny.json"
    scene.write_text(json.dumps(tiny_scene(name="json")))
    extra = ["-o", tmp_path / "out.exr", "--in-process"] if command == "render" else []
    r = clfarm_in_process(command, scene, *extra, *options, env={"CLFARM_URL": "http://127.0.0.1:9"})
    assert r.exit_code == 2, said(r)
    assert f"{named}: only for a file that is imported (.gltf, .glb, .xml, .obj); {scene} is a clfarm scene" in said(r), said(r)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["tiny.json"]


@pytest.mark.parametrize("where", ["a-folder", "under-a-file"])
def test_import_to_an_output_it_cannot_write_is_exit_2_naming_it(tmp_path, where):
    """`clfarm import x.gltf -o FOLDER` was an IsADirectoryError traceback (exit 1) after the import;
    under a file it said `[Errno 20] ...` without naming -o."""
    from gltf_builder import quad_builder

    scene = tmp_path / "quad.gltf"
    scene.write_text(json.dumps(quad_builder().doc([])))
    (tmp_path / "a-file").write_text("a file, not a folder")
    target = {"a-folder": tmp_path, "under-a-file": tmp_path / "a-file" / "scene.json"}[where]
    r = clfarm_in_process("import", scene, "-o", target)
    assert r.exit_code == 2, said(r)
    assert said(r).startswith(f"-o {target}: cannot be written"), said(r)


def test_a_refusal_whose_detail_holds_its_error_prints_it_once(capsys):
    """`clfarm refine` of a photon job printed `job J: integrator.type: photon mapping cannot be refined ...`
    and then the same reason again as its error line; errors the detail does not hold are still listed."""
    import typer

    from service.cli import _exit_on_farm_error
    from service.client import FarmError

    reason = "integrator.type: photon mapping cannot be refined"
    with pytest.raises(typer.Exit) as refused:
        _exit_on_farm_error(FarmError(409, f"job abc: {reason}", [reason]))
    assert refused.value.exit_code == 2
    assert capsys.readouterr().err.count(reason) == 1
    with pytest.raises(typer.Exit):
        _exit_on_farm_error(FarmError(422, "the request is invalid", ["body.add_spp: Input should be greater than or equal to 1"]))
    assert "  body.add_spp: Input should be greater than or equal to 1" in capsys.readouterr().err
