"""PoCL's cache folder checked for files cut short before PoCL reads them.

PoCL keeps each program it builds as ``<cache>/<XX>/<hash>/program.bc`` (LLVM bitcode) and each
kernel's machine code beside it as a shared object (``<kernel>/<sizes>/<kernel>.so``), and takes a
file that is there at its word. One cut short (a full disk while it was written, a killed or
partial copy of the folder, a damaged disk) is never rebuilt: a truncated ``program.bc`` makes
every kernel of the program fail (``clCreateKernel failed: INVALID_KERNEL_NAME``), and a truncated
``.so`` makes PoCL abort the whole process at its ``dlopen`` (SIGABRT, no Python error). A worker
with such a cache died on its first tile, was started again by its supervisor, and died again, for
good; ``clfarm render`` could not render at all.

`remove_truncated_files` reads only the files' headers: an ELF file's program and section header
tables and its loaded segments must lie inside the file; a bitcode file's top-level blocks (each
says its length) must end inside it. A file that fails is deleted, so PoCL builds that program or
kernel again from source and stores it anew. A file in a layout this does not know (another ELF
class or byte order, bitcode records outside blocks) is kept: it is only damage that is sought.
"""

from __future__ import annotations

import contextlib
import logging
import os
import struct
from pathlib import Path
from typing import BinaryIO

log = logging.getLogger("clfarm.worker.device")

_BITCODE_MAGIC = b"BC\xc0\xde"
_BITCODE_WRAPPER_MAGIC = b"\xde\xc0\x17\x0b"
_ELF_MAGIC = b"\x7fELF"


def bitcode_is_whole(f: BinaryIO, size: int) -> bool:
    """False where a bitcode file's top-level blocks (or its wrapper's payload) run past its ``size``
    bytes (``f``: the file, read from its start; only the blocks' headers are read)."""
    base, end = 0, size
    head = f.read(20)
    if head.startswith(_BITCODE_WRAPPER_MAGIC):
        if len(head) < 20:
            return False
        base, length = struct.unpack_from("<II", head, 8)
        if base + length > size:
            return False
        end = base + length
        f.seek(base)
        head = f.read(20)
    if not head.startswith(_BITCODE_MAGIC):
        return False
    pos = 32  # in bits from `base`
    total = (end - base) * 8
    blocks = 0
    while total - pos >= 32:
        f.seek(base + pos // 8)
        chunk = f.read(16)  # a block's header: 2 bits, two short VBRs, the alignment and a 32-bit length
        bits = int.from_bytes(chunk, "little") >> (pos % 8)  # (LLVM reads each byte from its lowest bit up)
        if bits & 3 != 1:  # not ENTER_SUBBLOCK: zero padding at the end, or a layout not known here
            return blocks > 0
        at = 2
        for width in (8, 4):  # the block's id, its abbreviation width (VBRs: a high bit says more follows)
            while (bits >> at) & (1 << (width - 1)) and at < 96:
                at += width
            at += width
        pos = (pos + at + 31) & ~31
        if pos + 32 > total:
            return False
        f.seek(base + pos // 8)
        words = int.from_bytes(f.read(4), "little")
        pos += 32 + words * 32
        blocks += 1
    return blocks > 0 and pos <= total


def elf_is_whole(data: bytes, size: int) -> bool:
    """False where an ELF file's header tables or loaded segments lie past its ``size`` bytes
    (``data``: its first bytes, enough for the program headers)."""
    if len(data) < 52 or not data.startswith(_ELF_MAGIC):
        return False
    cls, order = data[4], data[5]
    if order != 1 or cls not in (1, 2):  # big-endian or unknown: not checked
        return True
    if cls == 2:
        if len(data) < 64:
            return False
        phoff, shoff = struct.unpack_from("<QQ", data, 0x20)
        phentsize, phnum, shentsize, shnum = struct.unpack_from("<HHHH", data, 0x36)
    else:
        phoff, shoff = struct.unpack_from("<II", data, 0x1C)
        phentsize, phnum, shentsize, shnum = struct.unpack_from("<HHHH", data, 0x2A)
    if phoff + phnum * phentsize > size or shoff + shnum * shentsize > size:
        return False
    if phoff + phnum * phentsize > len(data):
        return True  # (headers beyond what was read: a huge table, not damage)
    for i in range(phnum):
        at = phoff + i * phentsize
        if cls == 2:
            p_type, _flags, p_offset, _vaddr, _paddr, p_filesz = struct.unpack_from("<IIQQQQ", data, at)
        else:
            p_type, p_offset, _vaddr, _paddr, p_filesz = struct.unpack_from("<IIIII", data, at)
        if p_type == 1 and p_offset + p_filesz > size:  # PT_LOAD
            return False
    return True


def _is_whole(path: Path) -> bool:
    with open(path, "rb") as f:
        size = os.fstat(f.fileno()).st_size
        if path.suffix == ".so":
            return elf_is_whole(f.read(1 << 16), size)
        return bitcode_is_whole(f, size)


def remove_truncated_files(cache: str) -> list[Path]:
    """Delete the ``program.bc`` and ``.so`` files under PoCL's cache folder ``cache`` that are cut
    short, with a warning each; the deleted paths. A file that cannot be read or deleted is left
    (PoCL then meets it as before)."""
    removed: list[Path] = []
    for root, _dirs, files in os.walk(cache):
        for name in files:
            if name != "program.bc" and not name.endswith(".so"):
                continue
            path = Path(root) / name
            try:
                if _is_whole(path):
                    continue
            except OSError:
                continue
            with contextlib.suppress(OSError):
                path.unlink()
                removed.append(path)
                log.warning("PoCL's cache file %s was cut short (a full disk or a partial copy?): deleted, PoCL builds it again", path)
    return removed
