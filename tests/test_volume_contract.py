"""The volume block of the scene contract, and reading grid files.

Every refusal names the field (``volume.transfer.points[2]: density must
increase``); grids load from .npy, raw (both byte orders) and NRRD into the
same float32 [z, y, x] array, and bad files are refused with the reason.
"""

from __future__ import annotations

import io

import numpy as np
import pytest

from service.scene import Limits, SceneError, validate_scene
from service.scene.volume import COLORMAPS, colormap_stops
from service.scene.volumefile import VolumeFileError, grid_dims, grid_problem, load_grid
from tests.volume_reference import volume_scene

SHA = "ab" * 32


def errors_of(d, limits=None):
    with pytest.raises(SceneError) as e:
        validate_scene(d, **({"limits": limits} if limits else {}))
    return e.value.messages


def base():
    return volume_scene(transfer={"points": [[0, 1, 1, 1, 0], [0.5, 1, 0.5, 0, 0.2], [1, 1, 1, 1, 0.5]]})


def test_a_volume_scene_validates():
    s = validate_scene(base())
    assert s.integrator.type == "volume" and s.volume.format == "npy"
    assert s.volume.reference_step == 1.0 and s.volume.early_termination == 0.99
    assert s.volume_file_ref() == "grid.npy" and s.asset_refs() == [] and s.file_refs() == []
    d = base()
    d["volume"].pop("file")
    d["volume"].update(asset=SHA, format="raw", dims=[4, 5, 6], dtype="uint16", byte_order="big")
    s = validate_scene(d)
    assert s.asset_refs() == [("volume.asset", SHA)] and s.volume_file_ref() is None


V = "volume."


@pytest.mark.parametrize(
    "patch,expected",
    [
        (
            lambda v: v["transfer"]["points"].__setitem__(2, [0.4, 1, 1, 1, 0.5]),
            V + "transfer.points[2]: density must increase (0.4 after 0.5)",
        ),
        (lambda v: v["transfer"]["points"].__setitem__(1, [0.5, -1, 1, 1, 0.5]), V + "transfer.points[1]: r, g, b must be >= 0"),
        (lambda v: v["transfer"]["points"].__setitem__(1, [0.5, 1, 1, 1, 1.5]), V + "transfer.points[1]: opacity a must be in [0, 1]"),
        (
            lambda v: v["transfer"]["points"].__setitem__(1, [0.5, 1, float("nan"), 1, 0.5]),
            V + "transfer.points[1][2]: must be a finite number",
        ),
        (lambda v: v["transfer"].update(points=[[0, 1, 1, 1, 0]]), V + "transfer.points: list should have at least 2 items"),
        (lambda v: v.update(transfer={"colormap": "jet", "opacity": [[0, 0], [1, 1]]}), V + "transfer.colormap: must be one of"),
        (
            lambda v: v.update(transfer={"colormap": "viridis", "opacity": [[0, 0], [0, 1]]}),
            V + "transfer.opacity[1]: density must increase",
        ),
        (
            lambda v: v.update(transfer={"colormap": "viridis", "opacity": [[0, 0], [1, 2]]}),
            V + "transfer.opacity[1]: opacity a must be in [0, 1]",
        ),
        (
            lambda v: v.update(transfer={"colormap": "gray", "opacity": [[0, 0], [1, 1]], "range": [1, 0]}),
            V + "transfer.range: the upper density must be greater than the lower",
        ),
        (
            lambda v: v.update(transfer={"colormap": "gray", "points": []}),
            V + "transfer: a transfer function has exactly one of points or colormap",
        ),
        (lambda v: v.update(step=0), V + "step: must be > 0"),
        (lambda v: v.update(step=1e-6), V + "step: 1e-06 makes 3464102 steps across the bounds' diagonal"),
        (lambda v: v.update(reference_step=-1), V + "reference_step: must be > 0"),
        (lambda v: v.update(density_scale=float("inf")), V + "density_scale: must be a finite number"),
        (lambda v: v.update(early_termination=1.5), V + "early_termination: must be <= 1"),
        (lambda v: v.update(bounds={"min": [0, 0, 0], "max": [1, 0, 1]}), V + "bounds.max: y must be greater than min y"),
        (lambda v: v.update(bounds={"min": [0, 0, float("inf")], "max": [1, 1, 1]}), V + "bounds.min[2]: must be a finite number"),
        (lambda v: v.update(file="head.vtk"), V + "file: must end in .npy, .raw or .nrrd, or give format"),
        (lambda v: v.update(asset=SHA), V + ": give exactly one of file or asset"),
        (lambda v: (v.pop("file"), v.update(asset="abc")), V + "asset: must be a lowercase hex sha256"),
        (lambda v: (v.pop("file"), v.update(asset=SHA)), V + "format: is required with asset"),
        (lambda v: v.update(file="g.raw"), V + "dims: is required with format raw"),
        (lambda v: v.update(file="g.raw", dims=[4, 4, 4]), V + "dtype: is required with format raw"),
        (lambda v: v.update(file="g.raw", dims=[0, 4, 4], dtype="uint8"), V + "dims[0]: must be >= 1"),
        (lambda v: v.update(file="g.raw", dims=[4, 4, 4], dtype="complex64"), V + "dtype: must be one of"),
        (lambda v: v.update(dims=[4, 4, 4]), V + "dims: only with format raw"),
        (lambda v: v.update(shading={"kd": -1}), V + "shading.kd: must be >= 0"),
        (lambda v: v.update(shading={"exponent": 0.5}), V + "shading.exponent: must be >= 1"),
        (lambda v: v.update(transform=[{"scale": 0}]), V + "transform[0].scale: scale factors must be non-zero"),
        (lambda v: v.update(densty_scale=2), V + "densty_scale: is not a known field"),
    ],
)
def test_refusals_name_the_field(patch, expected):
    d = base()
    patch(d["volume"])
    messages = errors_of(d)
    assert any(m.startswith(expected.replace(".:", ":")) for m in messages), messages


def test_cross_checks_with_the_integrator():
    d = base()
    d["integrator"] = {"type": "path"}
    assert errors_of(d) == ["volume: the path integrator does not draw volumes; set integrator.type to volume"]
    d = base()
    del d["volume"]
    assert "volume: is required with integrator.type volume" in errors_of(d)
    d = base()
    d["integrator"]["spp"] = 10**6
    assert errors_of(d, Limits(max_spp=64)) == ["integrator.spp: 1000000 exceeds the limit max_spp=64"]
    d = base()
    d["integrator"]["jiter"] = False
    assert errors_of(d) == ["integrator.jiter: is not a known field"]


def test_voxel_limit_for_raw_dims():
    d = base()
    d["volume"].update(file="g.raw", dims=[100, 100, 100], dtype="uint8")
    assert errors_of(d, Limits(max_volume_voxels=999_999)) == [
        "volume.dims: 100x100x100 = 1000000 voxels exceed the limit max_volume_voxels=999999"
    ]
    validate_scene(d, Limits(max_volume_voxels=1_000_000))


def test_transformed_step_limit_uses_the_world_diagonal():
    d = base()
    d["volume"].update(step=0.01, transform=[{"scale": 30}])  # diagonal 2*sqrt(3)*30 = 104 -> 10392 steps: fine
    validate_scene(d)
    d["volume"]["transform"] = [{"scale": 300}]
    assert any("steps across the bounds' diagonal" in m for m in errors_of(d))


def test_colormaps_are_linear_rgb_and_span_the_range():
    for name in COLORMAPS:
        stops = colormap_stops(name)
        assert stops.shape[1] == 3 and stops.min() >= 0.0 and stops.max() <= 1.0
    d = base()
    d["volume"]["transfer"] = {"colormap": "gray", "opacity": [[0.2, 0.0], [0.6, 0.8]]}
    pts = validate_scene(d).volume.control_points()
    # gray in linear RGB: sRGB->linear of the position along [0.2, 0.6]; opacity interpolated
    dens = np.linspace(0.2, 0.6, 9)
    rgb = np.stack([np.interp(dens, pts[:, 0], pts[:, c]) for c in (1, 2, 3)], 1)
    a = np.interp(dens, pts[:, 0], pts[:, 4])
    np.testing.assert_allclose(a, np.linspace(0.0, 0.8, 9), atol=1e-12)
    np.testing.assert_allclose(rgb[:, 0], np.linspace(0.0, 1.0, 9), atol=1e-12)  # two stops: black, white
    assert pts[0, 0] == 0.2 and pts[-1, 0] == 0.6


# -- grid files ------------------------------------------------------------------------


def _volume(**kw):
    d = base()
    d["volume"].update(kw)
    return validate_scene(d).volume


def test_npy_raw_and_nrrd_load_the_same_grid(tmp_path):
    rng = np.random.default_rng(0)
    g = rng.uniform(0, 1000, (3, 4, 5)).astype(np.float32)  # [z, y, x]
    buf = io.BytesIO()
    np.save(buf, g)
    npy = _volume()
    assert grid_dims(buf.getvalue(), npy) == (5, 4, 3)
    np.testing.assert_array_equal(load_grid(buf.getvalue(), npy), g)
    # a Fortran-ordered, float64 .npy holds the same values
    buf = io.BytesIO()
    np.save(buf, np.asfortranarray(g.astype(np.float64)))
    np.testing.assert_array_equal(load_grid(buf.getvalue(), npy), g)
    # every .npy version numpy writes: 1.0, 2.0 (4-byte header length), 3.0 (UTF-8 header)
    for version in ((1, 0), (2, 0), (3, 0)):
        buf = io.BytesIO()
        np.lib.format.write_array(buf, g, version=version)
        assert buf.getvalue()[6] == version[0]
        np.testing.assert_array_equal(load_grid(buf.getvalue(), npy), g)
    for order, dt in (("little", "<u2"), ("big", ">u2"), ("little", "<f4"), ("big", ">i2")):
        raw = _volume(file="g.raw", dims=[5, 4, 3], dtype=np.dtype(dt).name, byte_order=order)
        ints = np.rint(g).astype(dt) if dt[1] != "f" else g.astype(dt)
        np.testing.assert_array_equal(load_grid(ints.tobytes(), raw), ints.astype(np.float32))
    import nrrd

    path = tmp_path / "grid.nrrd"
    nrrd.write(str(path), g, index_order="C")
    data = path.read_bytes()
    vol = _volume(file="g.nrrd")
    assert vol.format == "nrrd" and grid_dims(data, vol) == (5, 4, 3)
    np.testing.assert_array_equal(load_grid(data, vol), g)


def test_bad_grid_files_are_refused_with_the_reason():
    npy = _volume()
    buf = io.BytesIO()
    np.save(buf, np.zeros((4, 4), np.float32))
    with pytest.raises(VolumeFileError, match=r"shape \(4, 4\); a volume needs 3 dimensions"):
        load_grid(buf.getvalue(), npy)
    buf = io.BytesIO()
    np.save(buf, np.full((2, 2, 2), np.nan, np.float32))
    with pytest.raises(VolumeFileError, match="NaN or infinite"):
        load_grid(buf.getvalue(), npy)
    buf = io.BytesIO()
    np.save(buf, np.zeros((2, 2, 2), np.complex64))
    with pytest.raises(VolumeFileError, match="needs real numbers"):
        load_grid(buf.getvalue(), npy)
    with pytest.raises(VolumeFileError, match="not a .npy file"):
        load_grid(b"hello world", npy)
    with pytest.raises(VolumeFileError, match="unsupported .npy version 4"):
        load_grid(b"\x93NUMPY\x04\x00" + bytes(64), npy)
    header = b"{'descr': '<f4', 'fortran_order': False, 'shape': (2, 2, 2), 'extra': 1}".ljust(63) + b"\n"
    with pytest.raises(VolumeFileError, match="cannot parse the .npy header"):
        load_grid(b"\x93NUMPY\x01\x00" + len(header).to_bytes(2, "little") + header + bytes(32), npy)
    buf = io.BytesIO()
    np.save(buf, np.zeros((10, 10, 10), np.float32))
    with pytest.raises(VolumeFileError, match="1000 voxels exceed the limit max_volume_voxels=999"):
        load_grid(buf.getvalue(), npy, max_voxels=999)
    assert "exceed the limit" in grid_problem(buf.getvalue(), npy, 999)
    assert grid_problem(buf.getvalue(), npy, 1000) is None
    raw = _volume(file="g.raw", dims=[4, 4, 4], dtype="uint16")
    with pytest.raises(VolumeFileError, match="has 100 bytes; dims 4x4x4 of uint16 need 128"):
        load_grid(bytes(100), raw)
    assert "need 128" in grid_problem(bytes(100), raw, 10**6)
    with pytest.raises(VolumeFileError, match="NRRD"):
        load_grid(b"not nrrd", _volume(file="g.nrrd"))
