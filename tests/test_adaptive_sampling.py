"""Adaptive sampling (worker/adaptive_sampling.py, ``integrator.noise_threshold``) with real kernels on PoCL.

The error target is checked against a high-spp reference of another seed computed here; easy blocks
(the sky) take fewer samples than hard ones (the lit sphere and floor); the image and the spp map are
the same for any tiling whose tile_size is a multiple of the block, and from run to run.
"""

from __future__ import annotations

import numpy as np
import pytest
from farm_fixtures import render_in_process, tiny_scene

from service.scene import SceneError, validate_scene
from service.scene.tiles import Tile
from worker.adaptive_sampling import BLOCK, RELATIVE_FLOOR, BlockError, next_round, pixel_blocks

THRESHOLD = 0.08
MAX_SPP = 1024
LUMA = np.array([0.2126, 0.7152, 0.0722])


def adaptive(tile: int = 16, seed: int = 1) -> dict:
    s = tiny_scene(32, 32, tile, spp=MAX_SPP, seed=seed)
    s["integrator"].update(noise_threshold=THRESHOLD, min_spp=8)
    return s


def block_errors(image, reference) -> np.ndarray:
    """Per 8x8 block: RMS of the pixels' relative luminance error against the reference (the estimate's own metric)."""
    y, ref = image.rgba[..., :3] @ LUMA, reference.rgba[..., :3] @ LUMA
    rel = (y - ref) / np.maximum(ref, RELATIVE_FLOOR)
    h, w = rel.shape
    return np.sqrt((rel**2).reshape(h // BLOCK, BLOCK, w // BLOCK, BLOCK).mean(axis=(1, 3)))


@pytest.fixture(scope="module")
def renders():
    image = render_in_process(adaptive())
    reference = render_in_process(tiny_scene(32, 32, 16, spp=4096, seed=99))  # another seed: independent samples
    return image, reference


def test_the_error_target_is_met_against_a_high_spp_reference(renders):
    image, reference = renders
    spp = image.spp.reshape(4, BLOCK, 4, BLOCK)[:, 0, :, 0]
    errors = block_errors(image, reference)
    stopped = spp < MAX_SPP  # blocks that stopped on their estimate (not at the spp cap)
    assert stopped.sum() >= 12, spp
    # The reference's own noise (4096 spp) adds a little; the estimate is per block, so allow some spread.
    assert errors[stopped].max() <= 1.5 * THRESHOLD, (errors, spp)
    hard = stopped & (spp > 8)  # blocks that needed more than min_spp
    assert hard.sum() >= 6 and np.sqrt(np.mean(errors[hard] ** 2)) <= 1.1 * THRESHOLD, (errors, spp)
    # Without adaptivity, min_spp everywhere misses the target: the comparison means something (1.85x the target
    # since the light selection's even half, which makes this sky-and-light scene less noisy: 2x before)
    coarse = render_in_process(tiny_scene(32, 32, 16, spp=8, seed=1))
    assert np.sqrt(np.mean(block_errors(coarse, reference) ** 2)) > 1.5 * THRESHOLD


def test_easy_blocks_take_fewer_samples_than_hard_ones(renders):
    image, _ = renders
    spp = image.spp.reshape(4, BLOCK, 4, BLOCK)[:, 0, :, 0]
    assert (image.spp.reshape(4, BLOCK, 4, BLOCK) == spp[:, None, :, None]).all()  # one count per block
    sky = spp[0, [0, 3]]  # top corners: only the environment's constant radiance
    assert (sky == 8).all(), spp
    assert spp[2:, 1:3].min() > 4 * sky.max(), spp  # the lit sphere and floor below
    assert image.spp.mean() < 0.6 * MAX_SPP


def test_tiled_equals_untiled_and_runs_repeat():
    tiled = render_in_process(adaptive(tile=16))
    untiled = render_in_process(adaptive(tile=32))
    again = render_in_process(adaptive(tile=16))
    assert (tiled.spp == untiled.spp).all() and (tiled.spp == again.spp).all()
    assert np.abs(tiled.rgba - untiled.rgba).max() <= 1e-5
    assert (tiled.rgba == again.rgba).all()


def test_the_frame_exr_has_the_spp_map(renders, tmp_path):
    from service.imaging.exr import read_exr, write_frame

    scene = validate_scene(adaptive())
    image, _ = renders
    write_frame(tmp_path / "f.exr", image, scene, 1.0, "test")
    channels, attrs = read_exr(tmp_path / "f.exr")
    assert (channels["spp"] == image.spp).all()
    assert attrs["clfarm:noise_threshold"] == pytest.approx(THRESHOLD)
    assert attrs["clfarm:spp_mean"] == pytest.approx(float(image.spp.mean()))


def test_blocks_follow_the_film_grid_and_never_leave_the_tile():
    blocks = pixel_blocks(Tile(3, 12, 4, 30, 16))
    assert [(b.x0, b.y0, b.x1, b.y1) for b in blocks[:3]] == [(12, 4, 16, 8), (16, 4, 24, 8), (24, 4, 30, 8)]
    assert sum(b.pixels for b in blocks) == 18 * 12


def test_the_estimate_is_the_standard_error_of_independent_rounds():
    rng = np.random.default_rng(0)
    est = BlockError((64, 64))
    sigma, mean, n = 0.5, 1.0, 0
    for size in (8, 8, 16, 32):
        m = mean + rng.normal(0, sigma / np.sqrt(size), (64, 64))  # a round's pixel means
        est.add(np.repeat(m[..., None], 4, axis=-1) * 2.0, np.full((64, 64), 2.0), size)
        n += size
    assert est.error() == pytest.approx(sigma / np.sqrt(n) / mean, rel=0.05)
    assert next_round(16, 0.2, 0.1, 8, 1024) == 16  # at most doubling
    assert next_round(64, 0.11, 0.1, 8, 1024) == 22  # the 1/N law with a 10 % margin
    assert next_round(1000, 0.5, 0.1, 8, 1024) == 24  # never past spp


@pytest.mark.parametrize(
    ("update", "field"),
    [({"noise_threshold": 0}, "noise_threshold"), ({"noise_threshold": 0.1, "min_spp": 2048}, "min_spp"), ({"min_spp": 1}, "min_spp")],
)
def test_bad_settings_name_the_field(update, field):
    s = adaptive()
    s["integrator"].update(update)
    with pytest.raises(SceneError, match=field):
        validate_scene(s)


def bright_edge(spp: int, seed: int, threshold: float | None = None) -> dict:
    """An emitter's edges cutting blocks over black, through a wide filter: blocks of very different spp side by side."""
    s = {
        "name": "edge",
        "camera": {"eye": [0, 0, 3], "target": [0, 0, 0], "fov": 40},
        "film": {"width": 32, "height": 32, "tile_size": 16, "filter": {"type": "gaussian", "radius": 2.0, "sigma": 0.5}},
        "integrator": {"type": "path", "spp": spp, "max_depth": 2, "seed": seed},
        "materials": {},
        "lights": [],
        "shapes": [{"type": "rectangle", "emission": [20, 20, 20], "transform": [{"scale": 0.45}, {"translate": [0.13, 0.07, 0]}]}],
    }
    if threshold is not None:
        s["integrator"].update(noise_threshold=threshold, min_spp=8)
    return s


def test_a_denser_block_does_not_outweigh_its_neighbour_at_a_bright_edge():
    """Each block's filter sums count at spp samples per pixel: unscaled, the border pixels of an edge block (many
    samples) beside the emitter's inside (few) lean to the edge block's radiance (block errors of 0.6 here)."""
    reference = render_in_process(bright_edge(4096, seed=9))
    image = render_in_process(bright_edge(MAX_SPP, seed=1, threshold=0.05))
    spp = image.spp.reshape(4, BLOCK, 4, BLOCK)[:, 0, :, 0]
    assert spp.max() >= 4 * spp.min(), spp  # the case: neighbours of very different spp
    assert block_errors(image, reference).max() <= 1.5 * 0.05, (block_errors(image, reference), spp)
