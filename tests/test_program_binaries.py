"""worker/program_binaries.py: programs stored as binaries and built from them again, on PoCL."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pyopencl as cl

from worker.program_binaries import ProgramBinaries, program_key

# float arithmetic whose last bits depend on the compiled code (a division, a sqrt, an exp)
KERNEL = """
__kernel void wobble(__global const float* x, __global float* y) {
    int i = get_global_id(0);
    float v = x[i];
    y[i] = sqrt(v * 1.7f + 0.3f) / (1.0f + exp(-v)) + native_sin(v) * 1e-3f;
}
"""


def _run(device, program) -> np.ndarray:
    x = np.linspace(-3.0, 5.0, 256, dtype=np.float32)
    mf = cl.mem_flags
    xb = cl.Buffer(device.ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=x)
    yb = cl.Buffer(device.ctx, mf.WRITE_ONLY, x.nbytes)
    cl.Kernel(program, "wobble")(device.queue, (len(x),), None, xb, yb)
    y = np.empty_like(x)
    cl.enqueue_copy(device.queue, y, yb)
    device.queue.finish()
    return y


def _fresh(device, store):
    """The same context and queue, an empty program cache, ``store`` as its binaries."""
    return dataclasses.replace(device, binaries=store, _programs={})


def _join_stores():
    import threading

    from worker.program_binaries import STORE_THREAD

    for t in threading.enumerate():
        if t.name == STORE_THREAD:
            t.join(timeout=120)


def test_a_stored_binary_builds_the_same_program(device, tmp_path):
    """The first Device.program builds from source and stores the binary; a fresh program cache
    over the same store builds from that binary, and the kernel's results are bit-identical."""
    store = ProgramBinaries(tmp_path / "bins")
    options = ("-cl-mad-enable",)
    first = _fresh(device, store)
    from_source = first.program(KERNEL, options)
    _join_stores()
    key = program_key(device, KERNEL, options)
    assert store.path(key).is_file() and store.path(key).stat().st_size > 0
    loaded = store.load(device, KERNEL, options)
    assert loaded is not None and "wobble" in loaded.kernel_names
    second = _fresh(device, store)
    assert np.array_equal(_run(device, second.program(KERNEL, options)).view(np.uint32), _run(device, from_source).view(np.uint32))


def test_the_key_follows_the_text_and_the_options(device):
    base = program_key(device, KERNEL, ())
    assert program_key(device, KERNEL, ()) == base
    assert program_key(device, KERNEL + " ", ()) != base
    assert program_key(device, KERNEL, ("-DX",)) != base


def test_a_bad_binary_is_deleted_and_the_program_built_from_source(device, tmp_path):
    """A truncated or foreign file under a program's key: load says None and removes it, and
    Device.program builds from source (then stores a good binary in its place)."""
    store = ProgramBinaries(tmp_path / "bins")
    options = ("-DBAD_BINARY_TEST",)
    path = store.path(program_key(device, KERNEL, options))
    path.parent.mkdir(parents=True)
    path.write_bytes(b"not a program binary" * 10)
    assert store.load(device, KERNEL, options) is None
    assert not path.exists()
    path.write_bytes(b"\x00" * 64)
    dev = _fresh(device, store)
    expected = _run(device, cl.Program(device.ctx, KERNEL).build(options=list(options)))
    assert np.array_equal(_run(device, dev.program(KERNEL, options)).view(np.uint32), expected.view(np.uint32))
    _join_stores()
    assert store.load(device, KERNEL, options) is not None


def test_no_store_no_files(device):
    """A device without binaries (every farm worker's) builds from source and stores nothing,
    not even where `clfarm render --in-process` keeps its binaries."""
    options = ("-DNO_STORE_TEST",)
    dev = dataclasses.replace(device, _programs={})
    assert dev.binaries is None
    path = ProgramBinaries.beside_pocl_cache().path(program_key(device, KERNEL, options))
    path.unlink(missing_ok=True)
    dev.program(KERNEL, options)
    _join_stores()
    assert not path.exists()


def test_a_cut_short_changed_or_moved_file_never_reaches_pocl(device, tmp_path):
    """PoCL reads past the end of a truncated binary (a segmentation fault, not an error): a stored
    file cut short, with one byte changed, or copied under another program's key is refused by
    its own header (load says None, the file is deleted) before PoCL sees it."""
    store = ProgramBinaries(tmp_path / "bins")
    options = ("-DCUT_SHORT_TEST",)
    _fresh(device, store).program(KERNEL, options)
    _join_stores()
    path = store.path(program_key(device, KERNEL, options))
    whole = path.read_bytes()
    assert store.load(device, KERNEL, options) is not None
    flipped = bytearray(whole)
    flipped[len(whole) // 2] ^= 0x40
    other = ("-DCUT_SHORT_OTHER",)
    for data, opts in ((whole[: len(whole) // 2], options), (whole[:200], options), (bytes(flipped), options), (whole, other)):
        target = store.path(program_key(device, KERNEL, opts))
        target.write_bytes(data)
        assert store.load(device, KERNEL, opts) is None
        assert not target.exists()


def test_the_programs_a_process_used_are_preloaded_by_the_next(device, tmp_path):
    """`remember_used` files the programs a store loaded or stored (recent.json); the next
    process's store `preload`s them from their binaries, and `load` hands out that program (the
    same results, bit for bit), once. A program not remembered, or a bad recent file, is loaded as before."""
    options, other = ("-DPRELOAD_TEST",), ("-DPRELOAD_OTHER",)
    first = ProgramBinaries(tmp_path / "bins")
    from_source = _fresh(device, first).program(KERNEL, options)
    _join_stores()
    first.remember_used()
    recent = json.loads((tmp_path / "bins" / "recent.json").read_text())
    assert recent == [[program_key(device, KERNEL, options), list(options)]]
    _fresh(device, first).program(KERNEL, other)  # (stored, not remembered)
    _join_stores()

    second = ProgramBinaries(tmp_path / "bins")
    second.preload(device)
    key = program_key(device, KERNEL, options)
    assert set(second._preloaded) == {key} and second._preloaded[key][1].result() is not None
    preloaded = second._preloaded[key][1].result()
    got = second.load(device, KERNEL, options)
    assert got is preloaded and not second._preloaded
    assert np.array_equal(_run(device, got).view(np.uint32), _run(device, from_source).view(np.uint32))
    assert second.load(device, KERNEL, other) is not None  # from its file, as without a preload

    # a program preloaded with other options than the key's (a changed recent file) is not handed out
    (tmp_path / "bins" / "recent.json").write_text(json.dumps([[key, ["-DNOT_ITS_OPTIONS"]]]))
    fourth = ProgramBinaries(tmp_path / "bins")
    fourth.preload(device)
    odd = fourth._preloaded[key][1].result()
    got = fourth.load(device, KERNEL, options)
    assert got is not None and got is not odd
    for bad in ("not json", '[["zz", []]]', '{"a": 1}', "[[1, 2, 3]]"):
        (tmp_path / "bins" / "recent.json").write_text(bad)
        third = ProgramBinaries(tmp_path / "bins")
        third.preload(device)
        assert not third._preloaded
