"""The building blocks of a device layout declaration: records, row sets and named constants.

A `Record` is one fixed-size device record (a BVH node, a material, a light):
its fields each name a scalar type, an element count and a byte offset. The
offsets are the declaration (the C builder, the host packers and the kernels
read by them); the generated struct lists the fields in declaration order, so
a field moved in the list without its offset (or an offset that the compiler
cannot honour) shows as an ``offsetof`` mismatch in tests/test_device_layout.py,
which compiles the structs and compares. A `Rows` set is a packet of SoA rows
(each GEOM_PACKET_W floats wide, so no fixed struct), and a `Constants` table
is a group of ``#define``s: codes, flags, sizes.

Everything here is plain standard library: setup.py and ``python -m
kernels.layout`` use it without numpy.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

# scalar types of the device records: (OpenCL C name, C name, numpy type code)
SCALARS = {"float": ("float", "float", "<f4"), "int": ("int", "int32_t", "<i4"), "uint": ("uint", "uint32_t", "<u4")}
WORD = 4  # every scalar is 4 bytes


class LayoutError(ValueError):
    pass


@dataclass(frozen=True)
class Field:
    name: str
    type: str  # a key of SCALARS
    offset: int  # bytes from the start of the record
    count: int = 1  # elements (an array when > 1)
    doc: str = ""

    @property
    def size(self) -> int:
        return WORD * self.count


@dataclass(frozen=True)
class Record:
    """A device record: ``name`` its struct type, ``prefix`` the prefix of its ``#define``s."""

    name: str
    prefix: str
    size: int  # bytes
    fields: tuple[Field, ...]
    doc: str = ""

    def __post_init__(self) -> None:
        if self.size % WORD:
            raise LayoutError(f"{self.name}: size {self.size} is not a whole number of words")
        spans = []
        for f in self.fields:
            if f.type not in SCALARS:
                raise LayoutError(f"{self.name}.{f.name}: unknown type {f.type!r}")
            if f.offset % WORD or f.offset < 0 or f.offset + f.size > self.size:
                raise LayoutError(f"{self.name}.{f.name}: offset {f.offset} (+{f.size}) outside the {self.size}-byte record")
            spans.append((f.offset, f.offset + f.size, f.name))
        spans.sort()
        for (_, end, a), (start, _, b) in zip(spans, spans[1:], strict=False):
            if start < end:
                raise LayoutError(f"{self.name}: fields {a} and {b} overlap")

    @property
    def words(self) -> int:
        return self.size // WORD

    def field(self, name: str) -> Field:
        for f in self.fields:
            if f.name == name:
                return f
        raise KeyError(f"{self.name} has no field {name!r}")

    def word(self, name: str) -> int:
        """The field's offset in 4-byte words (how kernels index a record read as floats)."""
        return self.field(name).offset // WORD

    def defines(self) -> dict[str, int]:
        out = {f"{self.prefix}_WORDS": self.words}
        if self.size % 16 == 0:  # read as float4s: the record's stride in them
            out[f"{self.prefix}_FLOAT4S"] = self.size // 16
        out.update({f"{self.prefix}_{f.name.upper()}": f.offset // WORD for f in self.fields})
        return out

    def struct(self, lang: str) -> str:
        """The struct in declaration order, padded to the declared offsets (lang: "opencl" or "c")."""
        col = 0 if lang == "opencl" else 1
        lines, at, pad = [], 0, 0
        for f in self.fields:
            if f.offset > at:  # a gap: explicit padding (only forward: a field out of order shows in offsetof)
                lines.append(f"    {SCALARS['uint'][col]} _pad{pad}[{(f.offset - at) // WORD}];")
                pad += 1
            dims = f"[{f.count}]" if f.count > 1 else ""
            lines.append(f"    {SCALARS[f.type][col]} {f.name}{dims};" + (f"  {comment(f.doc)}" if f.doc else ""))
            at = max(at, f.offset) + f.size
        if self.size > at:
            lines.append(f"    {SCALARS['uint'][col]} _pad{pad}[{(self.size - at) // WORD}];")
        return "typedef struct {\n" + "\n".join(lines) + f"\n}} {self.name};"

    def numpy_dtype(self) -> Any:  # a dict numpy reads as a dtype (typed Any: numpy wants its TypedDict)
        """``np.dtype(record.numpy_dtype())``: a structured dtype with the declared offsets."""
        return {
            "names": [f.name for f in self.fields],
            "formats": [(SCALARS[f.type][2], (f.count,)) if f.count > 1 else SCALARS[f.type][2] for f in self.fields],
            "offsets": [f.offset for f in self.fields],
            "itemsize": self.size,
        }


def packed(name: str, prefix: str, fields: Sequence[tuple], doc: str = "") -> Record:
    """A record whose fields follow each other with no gaps: (name, type, count[, doc]) each."""
    out, at = [], 0
    for spec in fields:
        fname, ftype, count = str(spec[0]), str(spec[1]), int(spec[2])
        out.append(Field(fname, ftype, at, count, str(spec[3]) if len(spec) > 3 else ""))
        at += WORD * count
    return Record(name, prefix, at, tuple(out), doc)


@dataclass(frozen=True)
class Rows:
    """A packet of SoA rows: defines ``{prefix}_ROWS`` and ``{prefix}_{ROW}_ROW`` per row."""

    prefix: str
    rows: tuple[str, ...]
    doc: str = ""

    def row(self, name: str) -> int:
        return self.rows.index(name)

    def defines(self) -> dict[str, int]:
        out = {f"{self.prefix}_ROWS": len(self.rows)}
        out.update({f"{self.prefix}_{r.upper()}_ROW": i for i, r in enumerate(self.rows)})
        return out


@dataclass(frozen=True)
class Constants:
    """Named integer constants (codes, flags, sizes), emitted as ``#define``s by their names."""

    values: dict[str, int] = field(default_factory=dict)
    doc: str = ""

    def defines(self) -> dict[str, int]:
        return dict(self.values)

    def __getitem__(self, name: str) -> int:
        return self.values[name]


def comment(text: str) -> str:
    """A comment valid in C89-style C and OpenCL C alike."""
    return f"/* {text} */"


def define_value(v: int) -> str:
    # INT32_MIN is not a literal in C: write it as an expression of int type
    return "(-2147483647 - 1)" if v == -(2**31) else str(v)
