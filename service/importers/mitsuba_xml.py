"""Mitsuba 3 XML: reading the file safely, with line numbers, includes and parameters.

The XML is parsed by defusedxml with DTDs forbidden outright (so no entity can
expand — "billion laughs" — and no external entity can be fetched: a file
with a ``<!DOCTYPE`` is refused). Each element keeps its file and line, so
that every refusal names them: ``scene.xml line 12: <bsdf type="blendbsdf">``.

`read_scene` returns the tree of `XNode` with:

* ``<include filename="..."/>`` replaced by the children of the included
  file's ``<scene>`` (the name confined to the scene's folder or the uploaded
  files; a cycle, or a depth past `MAX_INCLUDE_DEPTH`, refused);
* ``<default name=".." value=".."/>`` applied, overridden by ``-D name=value``,
  and every ``$name`` in an attribute value substituted (an undefined one refused; a ``-D`` no
  ``$name`` of the scene or its includes uses refused too, as Mitsuba 3's loader does: "Found
  unused parameters", a ``<default>`` of that name or not);
* at most `MAX_ELEMENTS` elements over all files, nested at most `MAX_NESTING` deep.
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field

from defusedxml import DefusedXmlException
from defusedxml.ElementTree import DefusedXMLParser

from .errors import ImportRefused
from .sources import Source

MAX_INCLUDE_DEPTH = 8
MAX_ELEMENTS = 200_000
MAX_NESTING = 64
PARAMETER = re.compile(r"\$([A-Za-z_][A-Za-z0-9_]*)")


@dataclass
class XNode:
    tag: str
    attrs: dict[str, str]
    line: int
    file: str
    children: list[XNode] = field(default_factory=list)

    def label(self) -> str:
        """``<bsdf type="diffuse" id="white"> (scene.xml line 12)``: how a message names the element."""
        shown = " ".join(f'{k}="{self.attrs[k]}"' for k in ("type", "name", "id") if k in self.attrs)
        return f"<{self.tag}{' ' + shown if shown else ''}> ({self.file} line {self.line})"


def _parse(data: bytes, file: str) -> XNode:
    lines: dict = {}

    class Builder(ET.TreeBuilder):
        def start(self, tag, attrs):
            el = super().start(tag, attrs)
            lines[el] = parser.parser.CurrentLineNumber
            return el

    parser = DefusedXMLParser(target=Builder(), forbid_dtd=True, forbid_entities=True, forbid_external=True)
    try:
        parser.feed(data)
        root = parser.close()
    except DefusedXmlException as e:
        raise ImportRefused(f"{file}: refused: {type(e).__name__} ({e}); DTDs and entities are not allowed in a scene") from None
    except ET.ParseError as e:
        raise ImportRefused(f"{file} line {e.position[0]}: not well-formed XML ({e})") from None
    count = 0

    def convert(el, depth: int) -> XNode:
        nonlocal count
        count += 1
        if count > MAX_ELEMENTS:
            raise ImportRefused(f"{file}: more than {MAX_ELEMENTS} XML elements")
        node = XNode(el.tag, dict(el.attrib), lines.get(el, 0), file)
        if depth > MAX_NESTING:
            raise ImportRefused(f"{node.label()}: elements nest deeper than {MAX_NESTING} levels")
        node.children = [convert(c, depth + 1) for c in el]
        return node

    return convert(root, 0)


def read_scene(data: bytes, file: str, source: Source, defines: dict[str, str], key: str | None = None) -> XNode:
    """The scene's element tree, includes expanded and parameters substituted."""
    root = _parse(data, file)
    if root.tag != "scene":
        raise ImportRefused(f"{root.label()}: the root element must be <scene>")
    version = root.attrs.get("version", "")
    if not version.startswith("3"):
        raise ImportRefused(f"{root.label()}: version '{version}' — only Mitsuba 3 scenes (version=\"3.x.x\") are supported")
    values = dict(defines)
    total = [0]
    used: set[str] = set()
    root.children = _expand(root.children, source, values, defines, [key or file], total, used)
    # Mitsuba 3.9.1 refuses these (probed: mi.load_file(path, nosuch="3") raises "Found unused parameters:
    # $nosuch=3"); accepted silently, a misspelt -D rendered the scene's default without a word.
    unused = [name for name in defines if name not in used]
    if unused:
        given, named = ", ".join(f"{n}={defines[n]}" for n in unused), " or ".join(f"${n}" for n in unused)
        raise ImportRefused(f"-D {given}: {root.file} (includes too) never uses {named}; Mitsuba 3 refuses an unused parameter too")
    return root


def _substitute(node: XNode, values: dict[str, str], used: set[str]) -> None:
    for k, v in node.attrs.items():
        if "$" in v:

            def repl(m: re.Match) -> str:
                if m.group(1) not in values:
                    raise ImportRefused(f'{node.label()}: ${m.group(1)} is not defined (give <default name="{m.group(1)}"> or -D)')
                used.add(m.group(1))
                return values[m.group(1)]

            node.attrs[k] = PARAMETER.sub(repl, v)


def _expand(
    children: list[XNode], source: Source, values: dict, defines: dict, stack: list[str], total: list[int], used: set[str]
) -> list[XNode]:
    out: list[XNode] = []
    for child in children:
        total[0] += 1
        if total[0] > MAX_ELEMENTS:
            raise ImportRefused(f"{child.label()}: more than {MAX_ELEMENTS} XML elements (includes counted)")
        if child.tag == "default":
            name, value = child.attrs.get("name"), child.attrs.get("value")
            if not name or value is None:
                raise ImportRefused(f"{child.label()}: <default> needs name and value")
            if name not in defines:  # -D wins over the file's default
                values[name] = value
            continue
        _substitute(child, values, used)
        if child.tag == "include":
            uri = child.attrs.get("filename")
            if not uri:
                raise ImportRefused(f"{child.label()}: <include> needs filename")
            where = child.label()
            key = source.key(uri, where)
            if key in stack:
                raise ImportRefused(f"{where}: includes '{uri}' again (an include cycle)")
            if len(stack) > MAX_INCLUDE_DEPTH:
                raise ImportRefused(f"{where}: includes nest deeper than {MAX_INCLUDE_DEPTH} files")
            if not uri.endswith(".xml"):
                raise ImportRefused(f"{where}: only .xml files can be included")
            sub = _parse(source.read(uri, where), uri)
            if sub.tag != "scene":
                raise ImportRefused(f"{sub.label()}: an included file's root element must be <scene>")
            out.extend(_expand(sub.children, source, values, defines, [*stack, key], total, used))
            continue
        child.children = _expand(child.children, source, values, defines, stack, total, used)
        out.append(child)
    return out
