"""Wavefront MTL materials → clfarm materials (the OBJ importer's mapping table; docs/import.md).

`parse_mtl` reads the statements of an .mtl file as exporters write them (Blender, Maya, 3ds Max, ZBrush,
MeshLab, Houdini, the PBR extension's ``Pr``/``Pm``/``Ke``); `map_mtl` maps one material:

* ``Pr`` or ``Pm`` (the PBR extension, Blender's exporter writes both with ``export_pbr_extensions``) → `gltf_pbr`:
  base_color ``Kd``, metallic ``Pm`` (0), roughness ``Pr`` (1), ``map_Kd`` its base colour texture (times ``Kd``
  where the material gives one, else alone: Blender leaves ``Kd`` out where a texture feeds the base colour);
* a file Blender wrote without the PBR extension (its header ``# Blender … MTL File``, the exporter's default) →
  `gltf_pbr` as Blender's own OBJ importer reads the Principled BSDF back: roughness 1 − √(``Ns``/1000) (Blender
  writes ``Ns`` = (1 − roughness)² · 1000), metallic ``Ka`` where ``illum`` is 3 (Blender writes ``Ka`` = metallic and
  illum 3 for a metallic material; ``Ka`` 1 and illum 2 for a dielectric), ``Ks`` (its Specular IOR Level) ≠ 0.5 and
  ``Ni`` ≠ 1.5 dropped (warning: gltf_pbr's F0 is 0.04);
* ``illum`` 4, 6, 7 (refraction) → `dielectric` of ior ``Ni`` (1.5; an ior ≤ 1: 1.5, warning);
* a ``Ks`` above 0 with ``Ns`` (Phong exponent) → `blinn_phong` (kd, ks, exponent max(Ns, 1)), ks scaled
  down where kd + ks > 1 (energy; warning);
* else → `diffuse` (``Kd``; ``map_Kd`` its reflectance texture);
* ``Ke`` above 0 → the shape's emission from both sides (``map_Ke`` its emission texture), as Blender writes emission
  and Cycles renders it;
* ``gltf_pbr`` is wrapped in ``two_sided`` (MTL has no sidedness; diffuse and blinn_phong shade both sides already);
* ``norm`` → `normal_map` (tangent space, linear); a ``bump``/``map_Bump`` height map is dropped (warning:
  clfarm takes tangent-space normal maps);
* ``map_d`` → `opacity` (cut at 0.5; warning); a constant ``d`` < 1 (or ``Tr`` > 0): opaque (warning);
* texture options: ``-s u v`` → the texture's ``scale``, ``-o u v`` → ``offset``, ``-clamp on`` → ``wrap:
  clamp``; ``-bm`` (bump multiplier) goes with the dropped height map; other options ignored (warning);
* file names: the rest of the line (spaces kept); backslashes (Windows exporters) read as ``/``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

# options of a map_ statement and how many numbers each takes (the MTL specification's)
_MAP_OPTIONS = {
    "-s": 3,
    "-o": 3,
    "-t": 3,
    "-bm": 1,
    "-mm": 2,
    "-clamp": 1,
    "-blendu": 1,
    "-blendv": 1,
    "-boost": 1,
    "-texres": 1,
    "-imfchan": 1,
    "-type": 1,
    "-cc": 1,
}
_MAPS = ("map_kd", "map_ks", "map_ke", "map_d", "map_bump", "bump", "norm", "map_pr", "map_pm", "map_ns", "map_ka", "disp", "refl")


@dataclass
class MapSpec:
    """One ``map_…`` statement: the file and the options given."""

    file: str
    options: dict[str, list[str]] = field(default_factory=dict)
    line: int = 0
    name: str = ""  # the statement as the file spells it (map_Bump)


@dataclass
class MtlMaterial:
    name: str
    line: int
    values: dict[str, list[float]] = field(default_factory=dict)  # kd, ks, ke, ns, ni, d, tr, pr, pm, illum
    maps: dict[str, MapSpec] = field(default_factory=dict)
    ignored: list[str] = field(default_factory=list)  # statements not mapped
    writer: str | None = None  # "blender" where the file's header says Blender wrote it (its own Ns/Ka/illum encoding)


def _writer(text: str) -> str | None:
    """``blender`` where the file's first line is Blender's exporter header (``# Blender 5.0.1 MTL File: 'x.blend'``)."""
    first = text.lstrip("\ufeff").split("\n", 1)[0].strip()
    words = first.lstrip("#").split()
    return "blender" if first.startswith("#") and len(words) >= 3 and words[0] == "Blender" and words[2] == "MTL" else None


def parse_mtl(text: str) -> dict[str, MtlMaterial]:
    """The materials of an .mtl file by name (a later ``newmtl`` of the same name replaces the earlier)."""
    out: dict[str, MtlMaterial] = {}
    current: MtlMaterial | None = None
    writer = _writer(text)
    for number, raw in enumerate(text.lstrip("\ufeff").splitlines(), 1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        words = line.split()
        key = words[0].lower()
        if key == "newmtl":
            current = MtlMaterial(" ".join(words[1:]), number, writer=writer)
            out[current.name] = current
        elif current is None:
            continue
        elif key in _MAPS:
            current.maps[key] = _map_spec(words[1:], number, words[0])
        elif key in ("kd", "ks", "ke", "ka", "ns", "ni", "d", "tr", "pr", "pm", "illum", "ps", "pc", "pcr", "aniso", "anisor", "tf"):
            try:
                current.values[key] = [float(w) for w in words[1:4]]
            except ValueError:
                current.ignored.append(f"line {number} ({line[:40]!r}): not numbers")
        else:
            current.ignored.append(f"line {number} ({words[0]})")
    return out


def _map_spec(words: list[str], line: int, name: str) -> MapSpec:
    options: dict[str, list[str]] = {}
    i = 0
    while i < len(words) and words[i].lower() in _MAP_OPTIONS:
        option, n = words[i].lower(), _MAP_OPTIONS[words[i].lower()]
        args = []
        for w in words[i + 1 : i + 1 + n]:
            try:
                float(w)
            except ValueError:
                if option not in ("-clamp", "-blendu", "-blendv", "-imfchan", "-type", "-cc"):
                    break  # (-s and -o take 1 to 3 numbers: the file name starts here)
            args.append(w)
        options[option] = args
        i += 1 + len(args)
    return MapSpec(" ".join(words[i:]).replace("\\", "/"), options, line, name)


@dataclass
class Mapped:
    material: dict
    emission: list[float] | None = None
    emission_texture: dict | None = None
    textures: list[str] = field(default_factory=list)  # the image files it references
    warnings: list[str] = field(default_factory=list)


def map_mtl(m: MtlMaterial, where: str, texture) -> Mapped:
    """One MTL material as a clfarm material; ``texture(spec, where, colour)`` gives an image texture dict
    (or None: the file is missing, with its own warning)."""
    out = Mapped(material={})
    warn = out.warnings.append
    val = m.values

    def rgb(key: str, default: list[float], top: float = 1.0) -> list[float]:
        v = val.get(key)
        if not v:
            return default
        c = (v * 3)[:3] if len(v) == 1 else (v + v[-1:] * 2)[:3]
        return [min(max(float(x), 0.0), top) for x in c]

    def scalar(key: str, default: float) -> float:
        return float(val[key][0]) if val.get(key) else default

    kd, ks = rgb("kd", [0.8, 0.8, 0.8]), rgb("ks", [0.0, 0.0, 0.0])
    illum = int(scalar("illum", 2))
    maps = m.maps
    color_tex = texture(maps["map_kd"], f"{where} map_Kd", True) if "map_kd" in maps else None
    if color_tex is not None and "kd" not in val:
        kd = [1.0, 1.0, 1.0]  # the texture alone (Blender writes no Kd where a texture feeds the base colour)
    if "pr" in val or "pm" in val:
        mat: dict = {"type": "gltf_pbr", "base_color": kd, "metallic": min(max(scalar("pm", 0.0), 0.0), 1.0)}
        mat["roughness"] = min(max(scalar("pr", 1.0), 0.01), 1.0)
        if color_tex is not None:
            mat["base_color_texture"] = color_tex
        if "map_pr" in maps or "map_pm" in maps:
            warn(f"{where}: map_Pr/map_Pm dropped (clfarm's metallic-roughness texture packs glTF's channels)")
    elif m.writer == "blender" and illum in (1, 2, 3):
        # Blender's default export (no PBR extension) encodes its Principled BSDF in the classic statements;
        # read them back as Blender's OBJ importer does (a Phong lobe of exponent Ns 0 and Ks 0.5 added ~20 %)
        metallic = sum(rgb("ka", [0.0, 0.0, 0.0])) / 3.0 if illum == 3 else 0.0
        roughness = 1.0 - min(max(scalar("ns", 0.0), 0.0), 1000.0) ** 0.5 / 1000.0**0.5
        mat = {"type": "gltf_pbr", "base_color": kd, "metallic": metallic, "roughness": max(roughness, 0.01)}
        if color_tex is not None:
            mat["base_color_texture"] = color_tex
        if abs(scalar("ks", 0.5) - 0.5) > 1e-6 and metallic < 1.0:
            warn(f"{where}: Ks {scalar('ks', 0.5):g} (Blender's Specular IOR Level) dropped: gltf_pbr's F0 is 0.04 (a level of 0.5)")
        if abs(scalar("ni", 1.5) - 1.5) > 1e-6 and metallic < 1.0:
            warn(f"{where}: Ni {scalar('ni', 1.5):g} dropped: gltf_pbr's F0 0.04 is an ior of 1.5")
    elif illum in (4, 6, 7):
        ior = scalar("ni", 1.5)
        if ior <= 1.0:
            warn(f"{where}: Ni {ior:g} with illum {illum} (refraction): ior 1.5 used")
            ior = 1.5
        mat = {"type": "dielectric", "ior": min(ior, 10.0)}
        if color_tex is not None:
            warn(f"{where}: map_Kd dropped on a refracting material (illum {illum})")
    elif max(ks) > 0.0 and "ns" in val:
        total = max(k + s for k, s in zip(kd, ks, strict=True))
        if total > 1.0:
            ks = [min(s, max(1.0 - k, 0.0)) for k, s in zip(kd, ks, strict=True)]
            warn(f"{where}: Kd + Ks > 1: Ks lowered to {[round(s, 4) for s in ks]} (energy conservation)")
        exponent = min(max(scalar("ns", 64.0), 1.0), 1e5)
        mat = {"type": "blinn_phong", "kd": color_tex if color_tex is not None else kd, "ks": ks, "exponent": exponent}
        if color_tex is not None and kd != [1.0, 1.0, 1.0]:
            warn(f"{where}: map_Kd replaces Kd {kd} (clfarm's kd texture is not multiplied by a colour)")
    else:
        mat = {"type": "diffuse", "reflectance": color_tex if color_tex is not None else kd}
        if color_tex is not None and kd not in ([1.0, 1.0, 1.0], [0.8, 0.8, 0.8]):
            warn(f"{where}: map_Kd replaces Kd {kd} (clfarm's reflectance texture is not multiplied by a colour)")
    ke = rgb("ke", [0.0, 0.0, 0.0], top=1e6)  # (radiance: Blender writes colour × strength)
    if max(ke) > 0.0:
        out.emission = ke
        if "map_ke" in maps:
            out.emission_texture = texture(maps["map_ke"], f"{where} map_Ke", True)
    if "norm" in maps:
        normal = texture(maps["norm"], f"{where} norm", False)
        if normal is not None:
            mat["normal_map"] = normal
    for key in ("map_bump", "bump"):
        if key in maps:
            kind = (maps[key].options.get("-type") or [""])[0]
            warn(
                f"{where}: {maps[key].name} (line {maps[key].line}) dropped: a height map{' ' + kind if kind else ''} "
                "(clfarm takes normal maps: 'norm')"
            )
    d = scalar("d", 1.0) if "d" in val else 1.0 - scalar("tr", 0.0)
    if "map_d" in maps:
        opacity = texture(maps["map_d"], f"{where} map_d", False)
        if opacity is not None:
            mat["opacity"] = opacity
            warn(f"{where}: map_d is a cut-out at 0.5 (clfarm has no partial transparency)")
    elif d < 1.0 and mat["type"] != "dielectric":
        warn(f"{where}: d {d:g} (dissolve) rendered opaque (clfarm has no partial transparency)")
    for key in ("map_ks", "map_ns", "map_ka", "disp", "refl"):
        if key in maps:
            warn(f"{where}: {maps[key].name} (line {maps[key].line}) dropped")
    if illum in (3, 5) and mat["type"] in ("diffuse", "blinn_phong"):
        warn(f"{where}: illum {illum} (ray-traced reflection) rendered as {mat['type']}")
    for key, what in (("ps", "sheen"), ("pc", "clearcoat"), ("aniso", "anisotropy")):
        if scalar(key, 0.0) > 0.0:
            warn(f"{where}: {key.capitalize()} ({what}) dropped")
    if m.ignored:
        warn(f"{where}: statements not read: {', '.join(m.ignored[:4])}{' …' if len(m.ignored) > 4 else ''}")
    # MTL says nothing of sides: diffuse and blinn_phong shade both by default, so gltf_pbr (one-sided on its own) is
    # wrapped to match, as Blender renders its exported meshes (until bench/blender_exports.py a back face was black)
    out.material = {"type": "two_sided", "bsdf": mat} if mat["type"] == "gltf_pbr" else mat
    return out
