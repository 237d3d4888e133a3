"""What a lighting TD's day on the farm found (round docs2: every documented workflow run for real).

Each test is one surprise of that day: it failed before its fix. The CLI runs in this process
(tests/inprocess_cli.py) against a real API and Redis (farm_fixtures.api_farm: no workers, so the
jobs stay queued), or renders in process with real kernels.
"""

from __future__ import annotations

import re

import pytest
from farm_fixtures import REPO, api_farm, shared_farm, tiny_scene  # noqa: F401
from inprocess_cli import clfarm_in_process


def test_the_job_table_shows_every_id_whole_on_a_narrow_terminal(api_farm, monkeypatch):
    """`clfarm status` in a 70-column pane (80 with a longer state) printed `d699172177…` beside a suspended job's note: the id,
    which every other command takes, could not be copied from the table."""
    from service import cli

    monkeypatch.setattr(cli.out, "_width", 70)  # a terminal pane (rich reads COLUMNS once, at the console's start)
    jid = api_farm.client.submit(tiny_scene(width=128, height=128, tile=4, name="tt susp"))["id"]  # 0/1024 tiles: a wide column
    api_farm.client.patch_job(jid, suspended=True)
    r = clfarm_in_process("status", env={"CLFARM_URL": api_farm.url})
    assert r.exit_code == 0, r.output
    assert jid in r.stdout, r.stdout
    api_farm.client.delete(jid)


def test_an_unreachable_farm_is_named_with_what_to_do():
    """`cannot reach the farm: [Errno 111] Connection refused` named neither the URL it tried nor
    what to do: with a stale CLFARM_URL (the farm stopped, restarted on another port) a TD could not
    tell which farm it meant."""
    from service.localfarm import free_port

    url = f"http://127.0.0.1:{free_port()}"
    r = clfarm_in_process("status", env={"CLFARM_URL": url})
    said = " ".join(r.stderr.split())
    assert r.exit_code == 3, said
    assert f"cannot reach the farm at {url}" in said and "clfarm up" in said and "CLFARM_URL" in said, said


def test_what_render_in_process_and_denoise_write_is_the_users_file(tmp_path):
    """`render --in-process -o` and `denoise -o` wrote 0600 files (the farm's private writers) while
    `fetch` and `import` wrote 0644: a compositor reading the shot's folder could not open the frame.
    The mode now follows the umask, as a file the user made would."""
    import json
    import os

    scene = tmp_path / "scene.json"
    scene.write_text(json.dumps(tiny_scene(width=16, height=16, spp=2)))
    out, preview, denoised = tmp_path / "shot" / "f.exr", tmp_path / "shot" / "f.png", tmp_path / "shot" / "f-dn.exr"
    old = os.umask(0o027)  # a studio's: the group reads, others nothing
    try:
        r = clfarm_in_process("render", scene, "-o", out, "--preview", preview, "--in-process")
        assert r.exit_code == 0, r.output
        d = clfarm_in_process("denoise", out, "-o", denoised)
        assert d.exit_code == 0, d.output
    finally:
        os.umask(old)
    for path in (out, preview, denoised):
        assert oct(path.stat().st_mode & 0o777) == oct(0o640), path


def test_status_of_a_state_that_does_not_exist_names_the_option(api_farm):
    """`clfarm status --state bogus` printed the API's `query.status: Input should be ...`: an option
    the command does not have. The states are service.jobs.JobState's."""
    from service.cli import JOB_STATES
    from service.jobs import JobState

    assert JOB_STATES == tuple(s.value for s in JobState)
    r = clfarm_in_process("status", "--state", "rendering", env={"CLFARM_URL": api_farm.url})
    said = " ".join(r.output.split())
    assert r.exit_code == 2 and "--state" in said and "query.status" not in said and "cancelled" in said, said
    assert clfarm_in_process("status", "--state", "done", env={"CLFARM_URL": api_farm.url}).exit_code == 0


def test_a_farm_url_with_a_path_says_what_the_url_should_be(api_farm):
    """CLFARM_URL=http://host:8000/v1 (the API's prefix pasted in) made every command print `Not Found`
    and exit 2, with nothing to say that the URL was wrong: a job id looked missing."""
    r = clfarm_in_process("status", env={"CLFARM_URL": api_farm.url + "/v1"})
    said = " ".join(r.output.split())
    assert r.exit_code == 2 and "/v1/v1/jobs" in said and "without a path" in said, said
    gone = clfarm_in_process("status", "ffffffffffff", env={"CLFARM_URL": api_farm.url})  # a farm's own 404 stays its own
    assert gone.exit_code == 2 and "job ffffffffffff not found" in " ".join(gone.output.split()), gone.output


def test_an_import_option_value_that_is_wrong_is_not_called_an_invalid_scene(tmp_path):
    """`render plane.gltf --resolution 64` and `--camera nosuch` printed `the scene is invalid:` above
    the option's message: a TD looked for a mistake in a file that had none."""
    gltf = REPO / "examples" / "import" / "quad_and_light.gltf"
    for option in (("--resolution", "64"), ("--camera", "nosuch")):
        r = clfarm_in_process("render", gltf, "-o", tmp_path / "out.exr", "--in-process", *option)
        said = " ".join(r.output.split())
        assert r.exit_code == 2 and said.startswith(option[0]) and "scene is invalid" not in said, said
    bad = tmp_path / "bad.json"
    bad.write_text('{"camera": {"eye": [0, 0, 1], "target": [0, 0, 0], "fov": 40}, "film": {"width": 0, "height": 8}}')
    r = clfarm_in_process("render", bad, "-o", tmp_path / "out.exr", "--in-process")  # a scene's own mistake: as before
    assert r.exit_code == 2 and "the scene is invalid" in r.output and "film.width" in r.output, r.output


def test_refine_and_retry_wait_until_the_job_is_done(shared_farm):
    """`submit --wait` watches to the end, `refine` and `retry` had no --wait: a script's
    `clfarm refine J --spp +8 && clfarm fetch J` fetched the job mid-round (409) unless it polled."""
    env = {"CLFARM_URL": shared_farm.url}
    scene = tiny_scene(width=16, height=16, tile=8, spp=2, name="refine wait")
    scene["animation"] = {
        "start": 1,
        "end": 2,
        "tracks": [{"target": "camera.fov", "keys": [{"frame": 1, "value": 40}, {"frame": 2, "value": 45}]}],
    }
    jid = shared_farm.client.submit(scene)["id"]
    assert shared_farm.wait_job(jid)["state"] == "done"
    r = clfarm_in_process("retry", jid, "--frame", 2, "--wait", env=env)
    assert r.exit_code == 0, r.output
    assert shared_farm.client.job(jid, tiles=False)["state"] == "done"  # at once: --wait waited

    still = shared_farm.client.submit(tiny_scene(width=16, height=16, tile=8, spp=2, name="refine wait still"))["id"]
    assert shared_farm.wait_job(still)["state"] == "done"
    r = clfarm_in_process("refine", still, "--spp", "+2", "--wait", env=env)
    assert r.exit_code == 0, r.output
    job = shared_farm.client.job(still, tiles=False)
    assert job["state"] == "done" and job["spp"] == 4, job


def test_resolution_sets_a_clfarm_scenes_film_for_a_quick_look(tmp_path, api_farm):
    """`render shot.json --resolution 64x64` was refused (only for imports): a TD iterating on a JSON
    scene edited its film for every look at a lower resolution, as Arnold's `kick -r W H` and
    Houdini's `husk --res W H` spare them. The crop scales with the film (the same region)."""
    import json

    from service.imaging.exr import read_exr

    scene = tiny_scene(width=64, height=32, spp=2)
    path = tmp_path / "shot.json"
    path.write_text(json.dumps(scene))
    r = clfarm_in_process("render", path, "-o", tmp_path / "small.exr", "--in-process", "--resolution", "16x8")
    assert r.exit_code == 0, r.output
    channels, _ = read_exr(tmp_path / "small.exr")
    assert channels["R"].shape == (8, 16)
    assert json.loads(path.read_text()) == scene  # the file as it was

    scene["film"]["crop"] = {"x0": 16, "y0": 8, "x1": 33, "y1": 24}
    path.write_text(json.dumps(scene))
    jid = clfarm_in_process("submit", path, "--resolution", "32x16", env={"CLFARM_URL": api_farm.url}).stdout.split()[0]
    film = api_farm.client.http.get(f"/v1/jobs/{jid}/scene").json()["film"]
    assert (film["width"], film["height"]) == (32, 16)
    assert film["crop"] == {"x0": 8, "y0": 4, "x1": 17, "y1": 12}  # outward to whole pixels: 16.5 -> 17
    api_farm.client.delete(jid)

    bad = clfarm_in_process("render", path, "-o", tmp_path / "x.exr", "--in-process", "--resolution", "64")
    assert bad.exit_code == 2 and "--resolution: '64' is not WxH" in " ".join(bad.output.split()), bad.output


def test_the_wrote_line_names_the_preview_too(shared_farm, tmp_path):
    """`render --preview P` and `fetch --preview P` printed the same `wrote OUT.exr ...` line as
    without it: nothing said the preview had been written, or where."""
    import json

    scene = tiny_scene(width=16, height=16, tile=8, spp=2, name="wrote line")
    path = tmp_path / "shot.json"
    path.write_text(json.dumps(scene))
    r = clfarm_in_process("render", path, "-o", tmp_path / "a.exr", "--preview", tmp_path / "a.png", "--in-process")
    flat = "".join  # (rich folds a long path at the console's width: compared without whitespace)
    assert r.exit_code == 0 and flat(f"wrote {tmp_path / 'a.exr'} and {tmp_path / 'a.png'} in ".split()) in flat(r.stderr.split()), r.stderr
    jid = shared_farm.client.submit(scene)["id"]
    assert shared_farm.wait_job(jid)["state"] == "done"
    f = clfarm_in_process("fetch", jid, "-o", tmp_path / "b.exr", "--preview", tmp_path / "b.png", env={"CLFARM_URL": shared_farm.url})
    assert f.exit_code == 0 and flat(f"and {tmp_path / 'b.png'}".split()) in flat(f.stderr.split()), f.stderr
    assert (tmp_path / "a.png").stat().st_size > 0 and (tmp_path / "b.png").stat().st_size > 0


def test_render_of_an_animation_without_frame_renders_its_first_frame_as_the_sequence_does(tmp_path):
    """`render shot.json -o out.exr` of a 6-frame turntable rendered frame 1 in process with the seed as written
    (not the sequence's frame 1) without a word, and through a farm the whole sequence, then refused to write -o.
    Now it renders the first frame exactly as `--frame 1` does (the sequence's frame 1) and says so on stderr, with
    how to render another or the sequence; --frame K's mistakes name --frame."""
    import json

    import OpenImageIO as oiio

    scene = tiny_scene(width=8, height=8, tile=8, spp=1)
    keys = [{"frame": 1, "value": 40}, {"frame": 6, "value": 50}]
    scene["animation"] = {"start": 1, "end": 6, "tracks": [{"target": "camera.fov", "keys": keys}]}
    path = tmp_path / "turntable.json"
    path.write_text(json.dumps(scene))
    out, first = tmp_path / "out.exr", tmp_path / "first.exr"
    r = clfarm_in_process("render", path, "-o", out, "--in-process")
    said = " ".join(r.stderr.split())
    assert (
        r.exit_code == 0 and "an animation of 6 frames (1-6): rendering frame 1 (another: --frame K" in said and "clfarm submit" in said
    ), said
    assert clfarm_in_process("render", path, "-o", first, "--in-process", "--frame", 1).exit_code == 0
    a, b = (oiio.ImageBuf(str(p)).get_pixels(oiio.FLOAT) for p in (out, first))
    assert a.shape == b.shape and (a == b).all(), "the first frame, as the sequence renders it"
    r = clfarm_in_process("render", path, "-o", out, "--in-process", "--frame", 9)
    said = " ".join(r.output.split())
    assert r.exit_code == 2 and said.startswith("--frame: 9 is outside the animation's frames 1-6"), said
    assert clfarm_in_process("render", path, "-o", out, "--in-process", "--frame", 6).exit_code == 0 and out.exists()


def test_fetch_and_retry_of_a_frame_the_job_lacks_say_it_alike(api_farm):
    """`fetch J --frame 9` said `--frame: 9 ... (frames 1..6)`, `retry J --frame 9` the API's
    `frame: 9 ... (frames 1-6)`: two spellings of one mistake. Both now name --frame and the frames
    as --frames writes them (a step too)."""
    scene = tiny_scene(width=8, height=8, tile=8, spp=1)
    keys = [{"frame": 1, "value": 40}, {"frame": 9, "value": 50}]
    scene["animation"] = {"start": 2, "end": 8, "step": 2, "tracks": [{"target": "camera.fov", "keys": keys}]}
    jid = api_farm.client.submit(scene)["id"]
    env = {"CLFARM_URL": api_farm.url}
    for command in (("fetch", jid, "-o", "/nonexistent/f.####.exr"), ("retry", jid)):
        r = clfarm_in_process(*command, "--frame", 3, env=env)
        said = " ".join(r.output.split())
        assert r.exit_code == 2 and said == f"--frame: 3 is not a frame of job {jid} (frames 2-8x2)", said
    api_farm.client.delete(jid)


def test_a_scene_file_that_is_not_json_is_named(tmp_path):
    """`render bad.json` said `scene is not valid JSON: ... at line 1 column 2`: which file, in a script
    that renders a shot's several, it did not say."""
    bad = tmp_path / "shot_010.json"
    bad.write_text("{bad")
    r = clfarm_in_process("render", bad, "-o", tmp_path / "o.exr", "--in-process")
    said = "".join(r.output.split())  # (rich folds a long path)
    assert r.exit_code == 2 and "".join(f"{bad} is not valid JSON: Expecting property name".split()) in said, r.output


def test_the_frames_listing_from_a_frame_the_job_lacks_names_the_parameter(api_farm):
    """`GET /v1/jobs/J/frames?from=9` answered 404 `frame: 9 is not a frame ...`: the route has no
    `frame`; its parameter is `from` (docs/big-jobs.md), named as the 422s name theirs."""
    scene = tiny_scene(width=8, height=8, tile=8, spp=1)
    scene["animation"] = {"start": 1, "end": 3, "tracks": [{"target": "camera.fov", "keys": [{"frame": 1, "value": 40}]}]}
    jid = api_farm.client.submit(scene)["id"]
    r = api_farm.client.http.get(f"/v1/jobs/{jid}/frames", params={"from": 9})
    assert r.status_code == 404 and r.json()["detail"] == f"query.from: 9 is not a frame of job {jid} (frames 1-3)", r.json()
    one = api_farm.client.http.get(f"/v1/jobs/{jid}/frames/9")  # the frame's own route: its path's frame, as before
    assert one.status_code == 404 and one.json()["detail"].startswith("frame: 9 is not a frame"), one.json()
    api_farm.client.delete(jid)


@pytest.mark.parametrize("text", ["６４x64", "6_4x64", "+64x64", "64x-4", "0x5", "64", "64x48x2", "1e3x4", "9999999999x4"])
def test_a_resolution_is_ascii_digits_w_x_h_or_refused_naming_the_option(text):
    """`int()` took fullwidth digits ('６４'), underscores and signs: --resolution read '６４x64' as 64x64
    (the red-team round's note). WxH of ASCII digits only, each at least 1."""
    from service.scene import SceneError
    from service.scene_files import parse_resolution

    with pytest.raises(SceneError, match=f"--resolution: '{re.escape(text)}' is not WxH"):
        parse_resolution(text)


def test_a_resolution_of_ascii_digits_reads_as_width_and_height():
    from service.scene_files import parse_resolution

    assert parse_resolution("640x480") == (640, 480) and parse_resolution(" 64X48 ") == (64, 48)
