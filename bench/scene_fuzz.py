"""Random user-like Mitsuba 3 scenes rendered by Mitsuba and by clfarm after import, compared against each one's noise.

``python -m bench.scene_fuzz --count N --seed S --out DIR`` writes DIR/fuzz_SSSS/scene.xml (and the meshes,
images and environment maps it names) for N scenes drawn from seeds S, S+1, ..., renders each with Mitsuba 3
(``--variant``, scalar_rgb by default) and with clfarm in-process (the importer's scene, `worker.render`) at the
same ``--spp``, two sampler seeds each, and prints one line per scene: the channel means' ratio (ours / Mitsuba),
its noise, and the 8×8-block error of ours against Mitsuba relative to the seed-to-seed noise of both renderers.
A scene whose means differ by more than max(0.5 %, 5 σ), or whose blocks disagree by more than 2.5× the noise,
is flagged ``FLAG``. DIR/results.json holds every figure; docs/fuzz-references.md what the runs found.

The scenes stay inside what docs/import.md calls supported (and exact): a floor, two to four objects (rectangle,
cube, sphere, disk, obj and ply meshes with smooth or flat normals and uvs) under random rotations, non-uniform
scales (not on spheres) and translations; BSDFs diffuse (an RGB, a bitmap or a checkerboard on shapes whose uvs
Mitsuba and clfarm share), conductor and roughconductor (presets, eta/k, Beckmann and GGX), dielectric,
roughdielectric, thindielectric, plastic, roughplastic, some inside ``twosided``; one or two emitters among area
(an overhead rectangle), point, spot, directional, constant and envmap (an EXR written here); a perspective
(random fov axis, near clip) or thinlens camera that looks at the objects; hdrfilm 64×64 or 96×64 with a box or
gaussian filter; the path integrator with random max_depth and rr_depth. Seeds from 2000, 3000 and 4000 add
each round's plugins (docs/fuzz-references.md has the table); the fourth (4000+) goes past what is exact on
purpose: bitmaps and checkerboards on cubes and spheres, OBJs without normals (with and without face_normals),
with per-corner vt/vn indices unlike v and with every face's winding turned, Mitsuba's twosided with two BSDFs,
and two to four emitters of different kinds. The fifth (5000+): Mitsuba's twosided with two reflective BSDFs on
every shape (open rectangles and disks too, their back faces seen), anisotropic roughconductors (alpha_u, alpha_v),
normalmaps on flat faces (rectangles, the prism PLY), to_uv scales with u and v apart, envmaps turned about a random
axis, directional, point and spot at once, area emitters on objects more often, orthographic cameras, portrait
and 5:3 films, max_depth 1, 2 and -1 more often. The sixth (6000+): ``mask`` (a 0/1 checkerboard or a nearest raw
bitmap opacity) on rectangles, cubes, OBJs and PLYs, a light inside glass (an emitting sphere or a point light inside
a dielectric or roughdielectric sphere or cube), a rectangle emitter seen edge-on, tinted glass (RGB
specular_reflectance and specular_transmittance, one channel low), Mitsuba's stratified, multijitter, orthogonal and
ldsampler samplers (clfarm renders Sobol': only the noise may change), mitchell (random B, C), catmullrom and lanczos
filters, hide_emitters, a constant sky with a sun-like directional light, 17×9 and 1:3 films, max_depth 1-3 and
rr_depth 1-2 more often; no normal maps (round 5's documented difference). The seventh (7000+): bitmap alphas on
roughconductors and roughdielectrics, bitmap area radiance, envmaps with a one- or two-texel sun, narrow spot lights,
emitters 10^±2 apart in power, principal point offsets. The eighth (8000+; `odd_transform`, `crop`, `textured_radiance`):
half the shapes but spheres under a mirroring scale (one or three axes), a sheared 16-number matrix, a 9-number matrix
or a six-step chain; half the films of 48+ pixels cropped (a window of 24+ pixels anywhere), a third of the perspective
and thin-lens sensors given a focal_length instead of a fov; a fifth of the BSDFs a float or a uniform spectrum grey,
a third of the conductors Mitsuba's default (no material: a mirror), a bitmap or checkerboard under half the plastics
on uv shapes, the PLY's diffuse its float vertex colours (a ``mesh_attribute``), one shape in ten no BSDF; textured
radiance (a bitmap, scaled or not, or a checkerboard of colours <= 1) on emitting objects and some overhead panels,
spots without a beam_width (Mitsuba's 3/4 of the cutoff); two in five integrators ``direct`` (emitter_samples /
bsdf_samples in a third); no masks. The ninth (9000+; its notes begin ``r9:`` or ``spec:``; counts over 9000-9159):
the XML's own structure: the emitters in an included lights.xml (68 of 160 scenes; 35 with the last one in more.xml,
included from lights.xml), the floor in an included floor.xml with its colour a ``$floor_colour`` of a ``<default>``
(28), ``sample_count`` as ``$spp`` (76), a top-level checkerboard by id that diffuse reflectances ``<ref>`` (40 %;
referenced in 10), the shared BSDF by ``<ref>`` inside a ``twosided`` (29); sampled spectra (``wavelength:value``, 3-6
pairs over 400-700, 380-780, 360-830, 450-650 or 420-680 nm; 89 scenes): on diffuse reflectances (10), plastic bases
(6), specular_reflectance tints (21), area radiance (51), point intensity (25; one number in 3 of 10), constant
radiance; textured alphas on cubes (11 cubes: Mitsuba's cube mesh) and on twosided back roughconductors (15), textured
plastic bases on cubes (7); the UV ball as a PLY (41 scenes: ASCII or binary little-endian, with or without normals,
float vertex colours) and as an OBJ of quads (35 % of OBJs); envmaps as Radiance .hdr (21) and with a translation
after the turn (16); a tent's radius, lanczos' lobes, a gaussian's stddev 0.25-0.8 (69), pixel_format rgb/rgba and
component_format float16 (51), far_clip past everything (30 %); ``<integrator type="path"/>`` or ``direct`` with
Mitsuba's defaults (17). Not drawn: a box's radius (Mitsuba refuses it), no integrator (Mitsuba's mi.render refuses
the scene), blackbody spectra (Mitsuba's RGB variants refuse them), masks and normal maps (documented differences).
``--only 3,7`` reruns scenes by index.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

UV_SHAPES = ("rectangle", "disk", "obj", "ply")  # uvs that Mitsuba and clfarm share (docs/import.md)
PRESETS = ("Au", "Ag", "Cu", "Al", "Cr", "Ni_palik", "W")
IORS = ("bk7", "water", "diamond", "acrylic glass", "pet")
# Mitsuba's two render seeds, far apart: Mitsuba 3.9.1's consecutive seeds are not independent renders (its sampler
# streams for seed s + 1 overlap those of seed s: two 128 spp renders of 5040 with seeds 0+1 against 2+3 disagree by
# 2.85x the noise their own differences show; seeds 2^21 apart give the same image), which made the seed-to-seed
# noise too small and flagged 5040 (docs/fuzz-references.md).
MITSUBA_SEEDS = (0, 104729)


@dataclass
class Draft:
    """One scene being written: its XML body and the side files it names."""

    rng: np.random.Generator
    parts: list[str] = field(default_factory=list)
    files: dict[str, bytes | np.ndarray] = field(default_factory=dict)
    wide: bool = False  # the second round's plugins and parameters too (seeds from 2000: `generate`)
    wider: bool = False  # and the third's (seeds from 3000): camera roll, shared materials by id, tent filters, emitters by to_world
    widest: bool = False  # and the fourth's (seeds from 4000): textured cubes and spheres, OBJ variants, two-BSDF twosided, 2-4 emitters
    fifth: bool = False  # and the fifth's (seeds from 5000): two-BSDF twosided on open shapes, anisotropy, normal maps, ...
    sixth: bool = False  # and the sixth's (seeds from 6000): masks, lights inside glass, edge-on emitters, samplers, filters, ...
    seventh: bool = False  # and the seventh's (seeds from 7000): bitmap roughness and radiance, a sun spot, narrow spots, shifts
    eighth: bool = False  # and the eighth's (seeds from 8000): mirrored/sheared/matrix transforms, crops, focal lengths, direct, ...
    ninth: bool = False  # and the ninth's (seeds from 9000): includes, shared textures, spectra, ball PLYs, quads, filter radii, ...
    defaults: dict[str, str] = field(default_factory=dict)  # the ninth round's <default>s besides seed ($name in the XML)
    shared_texture: bool = False  # the ninth round's top-level checkerboard, referenced by id from several BSDFs
    eye: tuple[float, float, float] = (0.0, 0.0, 0.0)  # the camera's origin (the sixth round's edge-on emitters face across it)
    notes: list[str] = field(default_factory=list)

    def u(self, lo: float, hi: float) -> float:
        return float(self.rng.uniform(lo, hi))

    def pick(self, seq):
        return seq[int(self.rng.integers(len(seq)))]

    def chance(self, p: float) -> bool:
        return bool(self.rng.random() < p)


def _rgb(v) -> str:
    return ", ".join(f"{c:.4g}" for c in v)


def _colour(d: Draft, lo: float = 0.1, hi: float = 0.9) -> str:
    return _rgb([d.u(lo, hi) for _ in range(3)])


def spectrum(d: Draft, name: str, lo: float, hi: float) -> str:
    """The ninth round's sampled spectrum (Mitsuba's ``wavelength:value`` pairs, 3-6 evenly spaced), over one of five
    ranges: the visible (400-700, 380-780), the matching functions' whole table (360-830) or a narrower band (450-650,
    420-680: Mitsuba takes a spectrum as 0 outside its samples)."""
    a, b = d.pick(((400, 700), (380, 780), (360, 830), (450, 650), (420, 680)))
    n = int(d.rng.integers(3, 7))
    pairs = ", ".join(f"{a + (b - a) * k / (n - 1):.0f}:{d.u(lo, hi):.4g}" for k in range(n))
    d.notes.append(f"spec:{name}{a}-{b}")
    return f'<spectrum name="{name}" value="{pairs}"/>'


# ---------------------------------------------------------------- side files


def uv_sphere_obj(n_u: int = 16, n_v: int = 8, style: str = "plain") -> str:
    """A unit UV sphere with uvs (OBJ text), written in one of four styles.

    ``plain``: smooth vertex normals, every corner's v/vt/vn indices equal. ``nonormals``: no ``vn`` (Mitsuba
    smooths it unless face_normals, clfarm shades it flat). ``crossed``: the same sphere with its ``vt`` and
    ``vn`` lists written in other orders, so each corner's three indices differ. ``reversed``: every face's
    winding turned (the vertex normals still point out)."""
    pos, uvs = _ball(n_u, n_v)
    n = len(pos)
    vt_of = list(range(n)) if style != "crossed" else [n - 1 - k for k in range(n)]  # vertex k's uv at line vt_of[k]
    vn_of = list(range(n)) if style != "crossed" else [(k * 7 + 3) % n for k in range(n)]  # 7 is prime to n (153)
    lines = ["v {:.6f} {:.6f} {:.6f}".format(*p) for p in pos]
    vt_lines, vn_lines = [""] * n, [""] * n
    for k in range(n):
        vt_lines[vt_of[k]] = f"vt {uvs[k][0]:.6f} {uvs[k][1]:.6f}"
        vn_lines[vn_of[k]] = "vn {:.6f} {:.6f} {:.6f}".format(*pos[k])
    lines += vt_lines + (vn_lines if style != "nonormals" else [])

    def corner(k: int) -> str:
        if style == "nonormals":
            return f"{k + 1}/{vt_of[k] + 1}"
        return f"{k + 1}/{vt_of[k] + 1}/{vn_of[k] + 1}"

    faces = []
    for j in range(n_v):
        for i in range(n_u):
            a = j * (n_u + 1) + i
            b, c, e = a + 1, a + n_u + 1, a + n_u + 2
            tris = ([(a, b, c)] if j > 0 else []) + ([(b, e, c)] if j < n_v - 1 else [])
            for t in tris:
                t = t[::-1] if style == "reversed" else t
                faces.append("f " + " ".join(corner(k) for k in t))
    return "\n".join(lines + faces) + "\n"


def _ball(n_u: int = 16, n_v: int = 8):
    """The UV sphere of `uv_sphere_obj`: positions, uvs and the rows of its (i, j) grid."""
    pos, uvs = [], []
    for j in range(n_v + 1):
        theta = math.pi * j / n_v
        for i in range(n_u + 1):
            phi = 2 * math.pi * i / n_u
            pos.append((math.sin(theta) * math.cos(phi), math.cos(theta), math.sin(theta) * math.sin(phi)))
            uvs.append((i / n_u, 1 - j / n_v))
    return pos, uvs


def ball_ply(binary: bool, normals: bool, colours: np.random.Generator) -> bytes:
    """The ninth round's smooth PLY: `uv_sphere_obj`'s sphere (16×8, the same triangles and uvs), with or without
    vertex normals (Mitsuba smooths a normal-less PLY), float vertex colours, ASCII or binary little-endian."""
    pos, uvs = _ball()
    n_u, n_v = 16, 8
    tris = []
    for j in range(n_v):
        for i in range(n_u):
            a = j * (n_u + 1) + i
            b, c, e = a + 1, a + n_u + 1, a + n_u + 2
            tris += ([(a, b, c)] if j > 0 else []) + ([(b, e, c)] if j < n_v - 1 else [])
    names = ["x", "y", "z"] + (["nx", "ny", "nz"] if normals else []) + ["u", "v", "red", "green", "blue"]
    rows = [(*p, *(p if normals else ()), *uv, *colours.uniform(0.05, 0.95, 3)) for p, uv in zip(pos, uvs, strict=True)]
    head = (
        f"ply\nformat {'binary_little_endian' if binary else 'ascii'} 1.0\nelement vertex {len(rows)}\n"
        + "".join(f"property float {n}\n" for n in names)
        + f"element face {len(tris)}\nproperty list uchar int vertex_indices\nend_header\n"
    )
    if not binary:
        body = "".join(" ".join(f"{c:.6f}" for c in r) + "\n" for r in rows) + "".join(f"3 {a} {b} {c}\n" for a, b, c in tris)
        return (head + body).encode()
    verts = np.asarray(rows, "<f4").tobytes()
    faces = b"".join(np.uint8(3).tobytes() + np.asarray(t, "<i4").tobytes() for t in tris)
    return head.encode() + verts + faces


def quad_ball_obj() -> str:
    """The ninth round's OBJ of polygons: `uv_sphere_obj`'s sphere with each band's two triangles one quad (a, b, e, c;
    the loaders fan-triangulate it along the other diagonal), the poles' rows triangles, normals and uvs per vertex."""
    pos, uvs = _ball()
    n_u, n_v = 16, 8
    lines = ["v {:.6f} {:.6f} {:.6f}".format(*p) for p in pos] + [f"vt {u:.6f} {v:.6f}" for u, v in uvs]
    lines += ["vn {:.6f} {:.6f} {:.6f}".format(*p) for p in pos]
    for j in range(n_v):
        for i in range(n_u):
            a = j * (n_u + 1) + i
            b, c, e = a + 1, a + n_u + 1, a + n_u + 2
            ring = (b, e, c) if j == 0 else (a, b, c) if j == n_v - 1 else (a, b, e, c)
            lines.append("f " + " ".join(f"{k + 1}/{k + 1}/{k + 1}" for k in ring))
    return "\n".join(lines) + "\n"


def prism_ply(colours: np.random.Generator | None = None) -> str:
    """A flat-shaded triangular prism (each face its own vertices, face normals, uvs) as ASCII PLY; ``colours``: with
    float red/green/blue per vertex (the eighth round's ``mesh_attribute`` reflectance), drawn from that generator."""
    tri = [(-1.0, -1.0), (1.0, -1.0), (0.0, 1.0)]
    verts, faces = [], []

    def quad(ps, n):
        base = len(verts)
        for p, uv in zip(ps, ((0, 0), (1, 0), (1, 1), (0, 1)), strict=True):
            verts.append((*p, *n, *uv))
        faces.append((base, base + 1, base + 2))
        faces.append((base, base + 2, base + 3))

    for k in range(3):
        (x0, y0), (x1, y1) = tri[k], tri[(k + 1) % 3]
        n = np.array([y1 - y0, -(x1 - x0), 0.0])
        n /= np.linalg.norm(n)
        quad([(x0, y0, -1), (x1, y1, -1), (x1, y1, 1), (x0, y0, 1)], tuple(n))
    for z, n in ((1.0, (0, 0, 1)), (-1.0, (0, 0, -1))):
        base = len(verts)
        order = tri if z > 0 else tri[::-1]
        for x, y in order:
            verts.append((x, y, z, *n, (x + 1) / 2, (y + 1) / 2))
        faces.append((base, base + 1, base + 2))
    names = ["x", "y", "z", "nx", "ny", "nz", "u", "v"]
    if colours is not None:
        names += ["red", "green", "blue"]
        verts = [(*v, *colours.uniform(0.05, 0.95, 3)) for v in verts]
    head = (
        "ply\nformat ascii 1.0\n"
        f"element vertex {len(verts)}\n"
        + "".join(f"property float {p}\n" for p in names)
        + f"element face {len(faces)}\nproperty list uchar int vertex_indices\nend_header\n"
    )
    body = "".join(" ".join(f"{c:.6f}" for c in v) + "\n" for v in verts)
    body += "".join(f"3 {a} {b} {c}\n" for a, b, c in faces)
    return head + body


def texture_image(rng: np.random.Generator) -> np.ndarray:
    """A 16×16 RGB picture whose halves and quadrants differ (so a flipped or shifted lookup shows)."""
    h = w = 16
    y, x = np.mgrid[0:h, 0:w] / 15.0
    img = np.stack([0.15 + 0.8 * x, 0.15 + 0.8 * y, 0.2 + 0.6 * ((x > 0.5) ^ (y > 0.25))], axis=-1)
    return (img * rng.uniform(0.7, 1.0, 3)).astype(np.float32)


def normal_map_image(rng: np.random.Generator) -> np.ndarray:
    """A 16×16 tangent-space normal map (RGB = (n + 1)/2, linear): bands tilted along u and v by a random slope."""
    y, x = np.mgrid[0:16, 0:16] / 15.0
    a, b = rng.uniform(-0.6, 0.6, 2)
    n = np.stack([a * np.sin(2 * np.pi * x), b * np.cos(2 * np.pi * y), np.ones_like(x)], axis=-1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    return ((n + 1) / 2).astype(np.float32)


def sky_image(rng: np.random.Generator, sun: bool = False) -> np.ndarray:
    """A 32×16 latitude-longitude sky: a gradient plus a soft bright patch; ``sun``: 128×64, the patch a sun of
    one or two texels 500-5000 times the sky (importance sampling's test: nearly all the light in a few texels)."""
    h, w = (16, 32) if not sun else (64, 128)
    v, uu = np.mgrid[0:h, 0:w]
    up = 1.0 - v / (h - 1)
    img = np.stack([0.2 + 0.5 * up, 0.25 + 0.5 * up, 0.4 + 0.6 * up], axis=-1)
    cu, cv = rng.integers(0, w), rng.integers(2, h // 2)
    if not sun:
        img += 4.0 * np.exp(-((uu - cu) ** 2 + (v - cv) ** 2) / 4.0)[..., None]
    else:
        img[cv, cu] += rng.uniform(500, 5000) * np.array([1.0, 0.9, 0.75])
        if rng.random() < 0.5:
            img[cv, (cu + 1) % w] += rng.uniform(200, 2000) * np.array([1.0, 0.9, 0.75])
    return img.astype(np.float32)


def roughness_image(rng: np.random.Generator) -> np.ndarray:
    """A 16×16 grey roughness map (alpha 0.03-0.6): bands along u, a square patch, so a flipped lookup shows."""
    y, x = np.mgrid[0:16, 0:16] / 15.0
    lo, hi = rng.uniform(0.03, 0.12), rng.uniform(0.3, 0.6)
    a = lo + (hi - lo) * (0.5 + 0.5 * np.sin(2 * np.pi * 2 * x)) * np.where((x < 0.5) & (y < 0.4), 0.3, 1.0)
    return np.repeat(a[..., None], 3, axis=-1).astype(np.float32)


# ---------------------------------------------------------------- plugins


def transform(d: Draft, kind: str, centre: tuple[float, float, float], size: float) -> str:
    """to_world: a scale (non-uniform except for spheres), a rotation about a random axis, then the centre; the eighth
    round's `odd_transform` on half the other shapes."""
    if d.eighth and kind != "sphere" and d.chance(0.5):
        return odd_transform(d, centre, size)
    if kind == "sphere":
        sc = f'<scale value="{size:.4g}"/>'
    else:
        s = [size * d.u(0.6, 1.4) for _ in range(3)]
        sc = f'<scale x="{s[0]:.4g}" y="{s[1]:.4g}" z="{s[2]:.4g}"/>'
    axis = d.rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    rot = f'<rotate x="{axis[0]:.4f}" y="{axis[1]:.4f}" z="{axis[2]:.4f}" angle="{d.u(-180, 180):.1f}"/>'
    tr = f'<translate x="{centre[0]:.4g}" y="{centre[1]:.4g}" z="{centre[2]:.4g}"/>'
    return f'<transform name="to_world">{sc}{rot}{tr}</transform>'


def odd_transform(d: Draft, centre: tuple[float, float, float], size: float) -> str:
    """The eighth round's to_worlds: ``mirror`` (a scale with one or three negative factors: the winding turns, the
    normals' transform does not), ``shear`` (a 16-number matrix T·R·H·S, H a shear of up to 0.4), ``matrix9`` (a
    3×3 R·S then a translate) or ``chain`` (six steps: two rotations, a scale between translations)."""
    kind = d.pick(("mirror", "mirror", "shear", "matrix9", "chain"))
    s = np.array([size * d.u(0.6, 1.4) for _ in range(3)])
    axis = d.rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    angle = math.radians(d.u(-180, 180))
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    rot = np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * k @ k  # Rodrigues
    tr = f'<translate x="{centre[0]:.4g}" y="{centre[1]:.4g}" z="{centre[2]:.4g}"/>'
    if kind == "mirror":
        flips = d.pick(((-1, 1, 1), (1, -1, 1), (1, 1, -1), (-1, -1, -1)))
        s *= flips
        d.notes.append(f"xf:mirror{''.join('xyz'[i] for i in range(3) if flips[i] < 0)}")
        return (
            f'<transform name="to_world"><scale x="{s[0]:.4g}" y="{s[1]:.4g}" z="{s[2]:.4g}"/>'
            f'<rotate x="{axis[0]:.4f}" y="{axis[1]:.4f}" z="{axis[2]:.4f}" angle="{math.degrees(angle):.1f}"/>{tr}</transform>'
        )
    if kind == "chain":
        b = d.rng.normal(size=3)
        b /= np.linalg.norm(b)
        off = [d.u(-0.3, 0.3) for _ in range(3)]
        d.notes.append("xf:chain")
        return (
            f'<transform name="to_world"><translate x="{off[0]:.3g}" y="{off[1]:.3g}" z="{off[2]:.3g}"/>'
            f'<rotate x="{axis[0]:.4f}" y="{axis[1]:.4f}" z="{axis[2]:.4f}" angle="{math.degrees(angle):.1f}"/>'
            f'<scale x="{s[0]:.4g}" y="{s[1]:.4g}" z="{s[2]:.4g}"/>'
            f'<rotate x="{b[0]:.4f}" y="{b[1]:.4f}" z="{b[2]:.4f}" angle="{d.u(-180, 180):.1f}"/>'
            f'<translate x="{-off[0]:.3g}" y="{-off[1]:.3g}" z="{-off[2]:.3g}"/>{tr}</transform>'
        )
    h = np.eye(3)
    i, j = d.pick(((0, 1), (0, 2), (1, 0), (1, 2), (2, 0), (2, 1)))
    h[i, j] = d.u(-0.4, 0.4)
    lin = rot @ (h if kind == "shear" else np.eye(3)) @ np.diag(s)
    if kind == "matrix9":
        d.notes.append("xf:matrix9")
        return f'<transform name="to_world"><matrix value="{" ".join(f"{v:.6g}" for v in lin.ravel())}"/>{tr}</transform>'
    m = np.eye(4)
    m[:3, :3], m[:3, 3] = lin, centre
    d.notes.append("xf:shear")
    return f'<transform name="to_world"><matrix value="{" ".join(f"{v:.6g}" for v in m.ravel())}"/></transform>'


def texture(d: Draft, name: str) -> str:
    if d.chance(0.5):
        d.files["tex.png"] = texture_image(d.rng)
        filt = d.pick(("bilinear", "nearest"))
        wrap = d.pick(("repeat", "mirror", "clamp"))
        s = d.u(1, 2.5)
        sv = s if not (d.fifth and d.chance(0.5)) else d.u(0.5, 3)  # the fifth round: u and v scaled apart
        shift = f'<translate x="{d.u(-0.5, 0.5):.3g}" y="{d.u(-0.5, 0.5):.3g}"/>' if d.wide and d.chance(0.5) else ""
        return (
            f'<texture type="bitmap" name="{name}"><string name="filename" value="tex.png"/>'
            f'<string name="filter_type" value="{filt}"/><string name="wrap_mode" value="{wrap}"/>'
            f'<transform name="to_uv"><scale x="{s:.3g}" y="{sv:.3g}"/>{shift}</transform></texture>'
        )
    s = int(d.rng.integers(2, 6))
    sv = s if not (d.fifth and d.chance(0.5)) else int(d.rng.integers(1, 7))
    shift = f'<translate x="{d.u(-0.5, 0.5):.3g}" y="{d.u(-0.5, 0.5):.3g}"/>' if d.wide and d.chance(0.5) else ""
    return (
        f'<texture type="checkerboard" name="{name}"><rgb name="color0" value="{_colour(d)}"/>'
        f'<rgb name="color1" value="{_colour(d)}"/><transform name="to_uv"><scale x="{s}" y="{sv}"/>{shift}</transform></texture>'
    )


def metal(d: Draft) -> str:
    if d.chance(0.6):
        return f'<string name="material" value="{d.pick(PRESETS)}"/>'
    eta = [d.u(0.1, 1.5) for _ in range(3)]
    k = [d.u(1.5, 4.5) for _ in range(3)]
    return f'<rgb name="eta" value="{_rgb(eta)}"/><rgb name="k" value="{_rgb(k)}"/>'


def rough(d: Draft, shape: str, textured: bool = True, anisotropic: bool = False) -> str:
    dist = d.pick(("beckmann", "ggx"))
    if anisotropic and d.fifth and d.chance(0.35):  # alpha_u != alpha_v (roughconductor; docs/import.md: the tangent warns)
        d.notes.append("aniso")
        return (
            f'<string name="distribution" value="{dist}"/><float name="alpha_u" value="{d.u(0.05, 0.2):.3g}"/>'
            f'<float name="alpha_v" value="{d.u(0.3, 0.6):.3g}"/>'
        )
    uv = shape in UV_SHAPES or (d.ninth and shape == "cube")  # the ninth round: a cube's textured alpha (Mitsuba's cube mesh)
    if d.seventh and uv and textured and d.chance(0.6):  # a bitmap alpha (exact with nearest; bilinear warns)
        d.files["rough.png"] = roughness_image(d.rng)
        filt = d.pick(("nearest", "nearest", "bilinear"))
        raw = d.pick(("true", "false"))
        alpha = (
            f'<texture type="bitmap" name="alpha"><string name="filename" value="rough.png"/><boolean name="raw" value="{raw}"/>'
            f'<string name="filter_type" value="{filt}"/><transform name="to_uv"><scale x="{d.u(1, 2):.3g}"/></transform></texture>'
        )
        d.notes.append(f"alpha-bitmap({filt}{'/raw' if raw == 'true' else ''})")
    elif d.wide and uv and d.chance(0.2) and textured:  # a checkerboard alpha (docs/import.md: exact)
        a0, a1 = d.u(0.05, 0.2), d.u(0.3, 0.6)
        alpha = (
            f'<texture type="checkerboard" name="alpha"><rgb name="color0" value="{a0:.3g}"/><rgb name="color1" value="{a1:.3g}"/>'
            f'<transform name="to_uv"><scale x="3" y="3"/></transform></texture>'
        )
        d.notes.append("alpha-checks")
    else:
        alpha = f'<float name="alpha" value="{d.u(0.08, 0.5):.3g}"/>'
    return f'<string name="distribution" value="{dist}"/>{alpha}'


def tint(d: Draft, name: str) -> str:
    if d.ninth and d.chance(0.1):
        return spectrum(d, name, 0.5, 1.0)
    return f'<rgb name="{name}" value="{_colour(d, 0.5, 1.0)}"/>' if d.wide and d.chance(0.3) else ""


def ior(d: Draft) -> str:
    ext = f'<float name="ext_ior" value="{d.u(1.0, 1.2):.3g}"/>' if d.wide and d.chance(0.2) else ""
    if d.chance(0.5):
        return f'<string name="int_ior" value="{d.pick(IORS)}"/>{ext}'
    return f'<float name="int_ior" value="{d.u(1.3, 1.8):.3g}"/>{ext}'


def bsdf(d: Draft, shape: str) -> str:
    """A random BSDF for a shape of kind ``shape`` (textures only where the uvs agree)."""
    kinds = ["diffuse", "diffuse", "conductor", "roughconductor", "dielectric", "roughdielectric", "plastic", "roughplastic"]
    if shape in ("rectangle", "disk"):
        kinds.append("thindielectric")
    if d.seventh:  # textured roughness more often
        kinds += ["roughconductor", "roughconductor", "roughdielectric"]
    kind = d.pick(kinds)
    if kind == "diffuse":
        textured = shape in UV_SHAPES or (d.widest and shape in ("cube", "sphere"))
        refl = texture(d, "reflectance") if textured and d.chance(0.4) else f'<rgb name="reflectance" value="{_colour(d)}"/>'
        if d.eighth and "texture" not in refl and d.chance(0.4):  # a grey as a float or a uniform spectrum
            tag = d.pick(("float", "spectrum"))
            refl = f'<{tag} name="reflectance" value="{d.u(0.1, 0.9):.3g}"/>'
            d.notes.append(f"mat:{tag}-reflectance")
        if d.ninth and "texture" not in refl and d.chance(0.3):  # a sampled spectrum
            refl = spectrum(d, "reflectance", 0.05, 0.95)
        if d.ninth and d.shared_texture and (shape in UV_SHAPES or shape == "cube") and d.chance(0.7):
            refl = '<ref name="reflectance" id="checks"/>'  # the top-level checkerboard, shared
            d.notes.append("r9:texture-ref")
        if d.eighth and shape == "ply" and d.chance(0.5):  # Mitsuba's mesh_attribute vertex_color (float colours)
            refl = '<texture type="mesh_attribute" name="reflectance"><string name="name" value="vertex_color"/></texture>'
            d.notes.append("mat:vertex-colours")
        if "texture" in refl and shape in ("cube", "sphere"):
            d.notes.append(f"{shape}:uvs-differ")
        body = f'<bsdf type="diffuse">{refl}</bsdf>'
    elif kind == "conductor":
        body = f'<bsdf type="conductor">{metal(d)}{tint(d, "specular_reflectance")}</bsdf>'
        if d.eighth and d.chance(0.35):  # no material: Mitsuba's default ("none", a perfect mirror), tinted or not
            body = f'<bsdf type="conductor">{_colour_or_none(d, "specular_reflectance")}</bsdf>'
            d.notes.append("mat:mirror")
    elif kind == "roughconductor":
        body = f'<bsdf type="roughconductor">{metal(d)}{rough(d, shape, anisotropic=True)}{tint(d, "specular_reflectance")}</bsdf>'
    elif kind == "dielectric":
        body = f'<bsdf type="dielectric">{ior(d)}{glass_tints(d, same=True)}</bsdf>'
    elif kind == "roughdielectric":
        body = f'<bsdf type="roughdielectric">{ior(d)}{rough(d, shape)}{glass_tints(d)}</bsdf>'
    elif kind == "thindielectric":
        body = f'<bsdf type="thindielectric">{ior(d)}{glass_tints(d)}</bsdf>'
    else:
        nl = str(d.chance(0.3)).lower()
        extra = rough(d, shape, textured=False) if kind == "roughplastic" else ""
        base = f'<rgb name="diffuse_reflectance" value="{_colour(d)}"/>'
        if d.eighth and (shape in UV_SHAPES or (d.ninth and shape == "cube")) and d.chance(0.5):  # a textured base under the coat
            base = texture(d, "diffuse_reflectance")
            d.notes.append(f"mat:{kind}-texture")
        elif d.ninth and d.chance(0.2):
            base = spectrum(d, "diffuse_reflectance", 0.05, 0.95)
        body = (
            f'<bsdf type="{kind}">{base}' f'<boolean name="nonlinear" value="{nl}"/>{ior(d)}{extra}{tint(d, "specular_reflectance")}</bsdf>'
        )
    reflective = ("diffuse", "conductor", "roughconductor", "plastic", "roughplastic")
    if d.fifth and kind in reflective and d.chance(0.7 if shape in ("rectangle", "disk") else 0.3):
        # Mitsuba's twosided with two BSDFs, on open shapes too (their back faces seen): any reflective pair
        back = face_bsdf(d, shape, d.pick(reflective))
        body = f'<bsdf type="twosided">{body}{back}</bsdf>'
        d.notes.append(f"two-bsdfs({back.split(chr(34))[1]})")
    elif kind == "diffuse" and d.widest and d.chance(0.3):  # Mitsuba's twosided with a BSDF for each side
        body = f'<bsdf type="twosided">{body}<bsdf type="diffuse"><rgb name="reflectance" value="{_colour(d)}"/></bsdf></bsdf>'
        d.notes.append("two-bsdfs")
    elif kind in ("diffuse", "conductor", "roughconductor", "plastic", "roughplastic") and d.chance(0.3):
        body = f'<bsdf type="twosided">{body}</bsdf>'
    d.notes.append(f"{shape}:{kind}{'(2s)' if 'twosided' in body else ''}")
    if d.eighth and d.chance(0.1):  # no BSDF at all: Mitsuba's default, a one-sided diffuse 0.5
        d.notes[-1] = f"{shape}:mat:none"
        return ""
    maskable = ("rectangle", "obj", "ply", "cube")  # (not the eighth round's: masks are Mitsuba's documented difference)
    if d.sixth and not d.eighth and kind in reflective and shape in maskable + ("disk",) and d.chance(0.3) and shape != "disk":
        body = mask(d, body)  # (a disk's drawn too, the other scenes unchanged: the importer refuses a mask on a disk)
    if d.fifth and not d.sixth and shape in ("rectangle", "ply") and d.chance(0.3):  # a normal map on flat faces (exact there)
        d.files["nrm.png"] = normal_map_image(d.rng)
        body = (
            '<bsdf type="normalmap"><texture type="bitmap" name="normalmap"><string name="filename" value="nrm.png"/>'
            f'<boolean name="raw" value="true"/><string name="filter_type" value="{d.pick(("bilinear", "nearest"))}"/>'
            f"</texture>{body}</bsdf>"
        )
        d.notes.append("normalmap")
    return body


def _colour_or_none(d: Draft, name: str) -> str:
    return f'<rgb name="{name}" value="{_colour(d, 0.5, 1.0)}"/>' if d.chance(0.5) else ""


def glass_tints(d: Draft, same: bool = False) -> str:
    """The sixth round's coloured glass: RGB specular_reflectance and specular_transmittance (spectral-like: one
    channel far from the others). ``same``: one colour for both (the smooth dielectric's exact case: the importer
    takes one tint)."""
    if not (d.sixth and d.chance(0.4)):
        return ""
    trans = [d.u(0.3, 1.0), d.u(0.3, 1.0), d.u(0.3, 1.0)]
    trans[int(d.rng.integers(3))] = d.u(0.05, 0.3)
    refl = trans if same else [d.u(0.4, 1.0) for _ in range(3)]
    d.notes.append("glass-tint" + ("" if same else "s"))
    return f'<rgb name="specular_reflectance" value="{_rgb(refl)}"/><rgb name="specular_transmittance" value="{_rgb(trans)}"/>'


def mask_image(rng: np.random.Generator) -> np.ndarray:
    """A 16×16 cut-out (0 or 1): a disc with a bar through it, off centre (a flipped or shifted lookup shows)."""
    y, x = np.mgrid[0:16, 0:16] + 0.5
    cx, cy = rng.uniform(5, 11, 2)
    keep = ((x - cx) ** 2 + (y - cy) ** 2 < 30) & ~(np.abs(y - cy - 1.5) < 1.5)
    return np.repeat(keep.astype(np.float32)[..., None], 3, axis=-1)


def mask(d: Draft, body: str) -> str:
    """The sixth round's ``mask``: opacity 0 or 1 (exact: Mitsuba blends stochastically, the same there), a 2-colour
    checkerboard with whole-number scales or a nearest-filtered raw bitmap."""
    if d.chance(0.5):
        s, sv = int(d.rng.integers(1, 5)), int(d.rng.integers(1, 5))
        lo, hi = ("0", "1") if d.chance(0.5) else ("1", "0")
        opacity = (
            f'<texture type="checkerboard" name="opacity"><rgb name="color0" value="{lo}"/><rgb name="color1" value="{hi}"/>'
            f'<transform name="to_uv"><scale x="{s}" y="{sv}"/></transform></texture>'
        )
        d.notes.append("mask:checks")
    else:
        d.files["mask.png"] = mask_image(d.rng)
        opacity = (
            '<texture type="bitmap" name="opacity"><string name="filename" value="mask.png"/><boolean name="raw" value="true"/>'
            '<string name="filter_type" value="nearest"/></texture>'
        )
        d.notes.append("mask:bitmap")
    return f'<bsdf type="mask">{opacity}{body}</bsdf>'


def glass_with_light(d: Draft, centre: tuple[float, float, float], size: float) -> str:
    """The sixth round's light inside glass: a glass sphere (or cube) around an emitting sphere, or a point light."""
    c = f'x="{centre[0]:.4g}" y="{centre[1]:.4g}" z="{centre[2]:.4g}"'
    outer = (
        f'<shape type="sphere"><point name="center" {c}/><float name="radius" value="{size:.4g}"/>'
        if d.chance(0.6)
        else f'<shape type="cube"><transform name="to_world"><scale value="{size * 0.8:.4g}"/><translate {c}/></transform>'
    )
    kind = d.pick(("dielectric", "roughdielectric"))
    glass = f'<bsdf type="{kind}">{ior(d)}{rough(d, "sphere", textured=False) if kind == "roughdielectric" else ""}</bsdf>'
    if d.chance(0.25):
        d.notes.append(f"point-in-{kind}")
        inner = f'<emitter type="point"><point name="position" {c}/><rgb name="intensity" value="{_colour(d, 2, 8)}"/></emitter>'
    else:
        d.notes.append(f"light-in-{kind}")
        inner = (
            f'<shape type="sphere"><point name="center" {c}/><float name="radius" value="{size * 0.4:.4g}"/>'
            f'<bsdf type="diffuse"><rgb name="reflectance" value="0"/></bsdf>'
            f'<emitter type="area"><rgb name="radiance" value="{_colour(d, 1, 6)}"/></emitter></shape>'
        )
    return f"{outer}{glass}</shape>{inner}"


def edge_on_emitter(d: Draft, centre: tuple[float, float, float], size: float) -> str:
    """The sixth round's rectangle emitter seen (nearly) edge-on: its plane holds the line to the camera, turned by
    a few degrees about it: a one-sided diffuse emitter whose front or back the camera grazes."""
    view = np.array(d.eye) - np.array(centre)
    view /= np.linalg.norm(view)
    side = np.cross(view, [0.0, 1.0, 0.0])
    side /= np.linalg.norm(side)
    tilt = math.radians(d.u(-4, 4))
    n = side * math.cos(tilt) + view * math.sin(tilt)  # the normal: across the view, a few degrees off
    up = np.cross(n, view)
    up /= np.linalg.norm(up)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = np.cross(up, n) * size, up * size * 0.7, n, centre
    d.notes.append(f"edge-on-emitter({math.degrees(tilt):.1f})")
    rows = " ".join(f"{v:.6g}" for v in m.ravel())
    return (
        f'<shape type="rectangle"><transform name="to_world"><matrix value="{rows}"/></transform>'
        f'<bsdf type="diffuse"><rgb name="reflectance" value="{_colour(d)}"/></bsdf>'
        f'<emitter type="area"><rgb name="radiance" value="{_colour(d, 1, 5)}"/></emitter></shape>'
    )


def face_bsdf(d: Draft, shape: str, kind: str) -> str:
    """A one-sided reflective BSDF (a twosided's back face): diffuse (RGB or texture), conductor, roughconductor, plastic."""
    if kind == "diffuse":
        refl = texture(d, "reflectance") if shape in UV_SHAPES and d.chance(0.4) else f'<rgb name="reflectance" value="{_colour(d)}"/>'
        return f'<bsdf type="diffuse">{refl}</bsdf>'
    if kind == "conductor":
        return f'<bsdf type="conductor">{metal(d)}{tint(d, "specular_reflectance")}</bsdf>'
    if kind == "roughconductor":
        return f'<bsdf type="roughconductor">{metal(d)}{rough(d, shape, textured=d.ninth, anisotropic=True)}</bsdf>'
    extra = rough(d, shape, textured=False) if kind == "roughplastic" else ""
    return f'<bsdf type="{kind}"><rgb name="diffuse_reflectance" value="{_colour(d)}"/>{ior(d)}{extra}</bsdf>'


def shape(d: Draft, centre: tuple[float, float, float], size: float) -> str:
    kind = d.pick(("sphere", "cube", "rectangle", "disk", "obj", "ply"))
    head = {"obj": '<string name="filename" value="ball.obj"/>', "ply": '<string name="filename" value="prism.ply"/>'}
    if kind == "obj":
        style = d.pick(("plain", "nonormals", "nonormals", "crossed", "reversed")) if d.widest else "plain"
        if d.ninth and d.chance(0.35):  # the ninth round: quads (polygons the loaders triangulate)
            style = "quads"
        name = "ball.obj" if style == "plain" else f"ball_{style}.obj"
        d.files[name] = (uv_sphere_obj(style=style) if style != "quads" else quad_ball_obj()).encode()
        head["obj"] = f'<string name="filename" value="{name}"/>'
        if style == "nonormals" and d.chance(0.6):
            head["obj"] += '<boolean name="face_normals" value="true"/>'
            style += "+face_normals"
        if style != "plain":
            d.notes.append(f"obj:{style}")
    if kind == "ply" and d.ninth and d.chance(0.5):  # the ninth round's smooth ball as a PLY (binary or not, normals or not)
        binary, normals = d.chance(0.5), d.chance(0.6)
        name = f"ball_{'bin' if binary else 'ascii'}{'' if normals else '_nonormals'}.ply"
        d.files[name] = ball_ply(binary, normals, d.rng)
        head["ply"] = f'<string name="filename" value="{name}"/>'
        d.notes.append(f"r9:ply-ball({'binary' if binary else 'ascii'}{'' if normals else ',no-normals'})")
    elif kind == "ply":  # the eighth round's with vertex colours (read only by a mesh_attribute reflectance)
        d.files["prism.ply"] = prism_ply(colours=d.rng if d.eighth else None).encode()
    flippable = ("rectangle", "disk") if not d.wide else ("rectangle", "disk", "cube", "obj", "ply", "sphere")
    flip = '<boolean name="flip_normals" value="true"/>' if kind in flippable and d.chance(0.2) else ""
    if flip:
        d.notes.append("flipped")
    place = transform(d, kind, centre, size)
    if kind == "sphere" and d.wide and d.chance(0.5):  # Mitsuba's own centre and radius
        place = (
            f'<point name="center" x="{centre[0]:.4g}" y="{centre[1]:.4g}" z="{centre[2]:.4g}"/><float name="radius" value="{size:.4g}"/>'
        )
    glow = ""
    if d.wide and d.chance(0.25 if d.fifth else 0.15):  # the object emits too (an area emitter on it)
        glow = f'<emitter type="area"><rgb name="radiance" value="{_colour(d, 0.5, 3)}"/></emitter>'
        d.notes.append(f"{kind}:emits")
        if d.ninth and d.chance(0.25):  # a sampled-spectrum radiance
            glow = f'<emitter type="area">{spectrum(d, "radiance", 0.5, 3)}</emitter>'
        if d.eighth and kind != "sphere" and d.chance(0.6):  # a textured radiance on the object (round 7: overhead only)
            glow = f'<emitter type="area">{textured_radiance(d)}</emitter>'
    material = '<ref id="shared"/>' if d.wider and "shared" in d.files and d.chance(0.5) else None
    if material:
        d.notes.append(f"{kind}:shared")
        if d.ninth and d.chance(0.3):  # the shared BSDF by reference inside a twosided
            material = f'<bsdf type="twosided">{material}</bsdf>'
            d.notes.append("r9:twosided-ref")
    return f'<shape type="{kind}">{head.get(kind, "")}{flip}{place}{material or bsdf(d, kind)}{glow}</shape>'


def power(d: Draft) -> float:
    """The seventh round's lights of very different powers: a factor 10^±2 on some emitters (1 otherwise)."""
    if d.seventh and d.chance(0.4):
        f = 10.0 ** d.u(-2, 2)
        d.notes.append(f"power{f:.2g}")
        return f
    return 1.0


def textured_radiance(d: Draft) -> str:
    """The eighth round's textured area radiance: a bitmap (nearest or bilinear, a to_uv scale sometimes) or a
    checkerboard of colours within [0, 1] (Mitsuba's RGB variants refuse more) with a to_uv scale."""
    if d.chance(0.5):
        d.files["glow.png"] = texture_image(d.rng)
        scale = f'<transform name="to_uv"><scale x="{d.u(1, 2.5):.3g}" y="{d.u(1, 2.5):.3g}"/></transform>' if d.chance(0.4) else ""
        d.notes.append("emit:radiance-bitmap")
        return (
            f'<texture type="bitmap" name="radiance"><string name="filename" value="glow.png"/>'
            f'<string name="filter_type" value="{d.pick(("nearest", "bilinear"))}"/>{scale}</texture>'
        )
    d.notes.append("emit:radiance-checks")
    return (
        f'<texture type="checkerboard" name="radiance"><rgb name="color0" value="{_colour(d, 0.3, 1.0)}"/>'
        f'<rgb name="color1" value="{_colour(d, 0.0, 0.3)}"/>'
        f'<transform name="to_uv"><scale x="{int(d.rng.integers(1, 5))}" y="{int(d.rng.integers(1, 5))}"/></transform></texture>'
    )


def emitter(d: Draft, kind: str) -> str:
    d.notes.append(f"emitter:{kind}")
    scale = power(d) if kind != "constant" else 1.0
    if kind == "area":
        w, h, y = d.u(0.5, 1.5), d.u(0.5, 1.5), d.u(3, 4.5)
        x, z = d.u(-1, 1), d.u(-1, 1)
        r = d.u(4, 10) / (w * h) * scale
        radiance = f'<rgb name="radiance" value="{_rgb([r * d.u(0.7, 1) for _ in range(3)])}"/>'
        if d.seventh and d.chance(0.5):  # a bitmap radiance (the texture's mean about 0.5: scaled by 2r)
            d.files["glow.png"] = texture_image(d.rng)
            radiance = (
                f'<texture type="bitmap" name="radiance"><string name="filename" value="glow.png"/>'
                f'<string name="filter_type" value="{d.pick(("nearest", "bilinear"))}"/></texture>'
            )
            d.notes.append("radiance-bitmap")
        if d.eighth and d.chance(0.4):  # a checkerboard (or scaled bitmap) radiance, colours <= 1: a larger, nearer panel
            radiance = textured_radiance(d)
            w, h, y = w * 1.5, h * 1.5, d.u(2.2, 3)
        elif d.ninth and d.chance(0.25):  # a sampled-spectrum radiance of about the RGB's level
            radiance = spectrum(d, "radiance", 0.5 * r, 1.2 * r)
        return (
            f'<shape type="rectangle"><transform name="to_world"><scale x="{w:.3g}" y="{h:.3g}"/>'
            f'<rotate x="1" angle="90"/><translate x="{x:.3g}" y="{y:.3g}" z="{z:.3g}"/></transform>'
            f'<emitter type="area">{radiance}</emitter></shape>'
        )
    if kind == "point":
        p = (d.u(-2, 2), d.u(2, 4), d.u(-2, 2))
        i = d.u(8, 25) * scale
        where = f'<point name="position" x="{p[0]:.3g}" y="{p[1]:.3g}" z="{p[2]:.3g}"/>'
        if d.wider and d.chance(0.5):
            where = f'<transform name="to_world"><translate x="{p[0]:.3g}" y="{p[1]:.3g}" z="{p[2]:.3g}"/></transform>'
        value = f'<rgb name="intensity" value="{_rgb([i * d.u(0.7, 1) for _ in range(3)])}"/>'
        if d.ninth and d.chance(0.3):  # a sampled spectrum, or one number as a spectrum
            value = spectrum(d, "intensity", 0.5 * i, 1.2 * i) if d.chance(0.7) else f'<spectrum name="intensity" value="{i:.4g}"/>'
        return f'<emitter type="point">{where}{value}</emitter>'
    if kind == "spot":
        p = (d.u(-3, 3), d.u(2.5, 4.5), d.u(-3, 3))
        cut = d.u(20, 45) if not (d.seventh and d.chance(0.6)) else d.u(2, 8)  # the seventh round: narrow spots
        i = d.u(20, 60) * scale
        if cut < 10:
            d.notes.append(f"spot{cut:.2g}")
        aim = (d.u(-0.5, 0.5), d.u(-0.5, 0.5)) if not d.eighth else None  # (the earlier rounds' order of draws)
        beam = f'<float name="beam_width" value="{cut * d.u(0.4, 0.9):.3g}"/>'
        if d.eighth and d.chance(0.4):  # Mitsuba's default beam_width, 3/4 of the cutoff
            beam = ""
            d.notes.append("emit:spot-default-beam")
        tx, tz = aim if aim is not None else (d.u(-0.5, 0.5), d.u(-0.5, 0.5))
        return (
            f'<emitter type="spot"><transform name="to_world"><lookat origin="{_rgb(p)}" target="{tx:.3g}, 0, '
            f'{tz:.3g}" up="0, 1, 0"/></transform><rgb name="intensity" value="{_rgb([i] * 3)}"/>'
            f'<float name="cutoff_angle" value="{cut:.3g}"/>{beam}</emitter>'
        )
    if kind == "directional":
        v = (d.u(-1, 1), -d.u(0.5, 1.5), d.u(-1, 1))
        way = f'<vector name="direction" x="{v[0]:.3g}" y="{v[1]:.3g}" z="{v[2]:.3g}"/>'
        if d.wider and d.chance(0.5):  # Mitsuba's directional shines along to_world's +z
            way = f'<transform name="to_world"><lookat origin="0, 0, 0" target="{_rgb(v)}" up="0, 1, 0"/></transform>'
        return f'<emitter type="directional">{way}' f'<rgb name="irradiance" value="{_rgb([d.u(1, 3) * scale] * 3)}"/></emitter>'
    if kind == "constant":
        value = f'<rgb name="radiance" value="{_colour(d, 0.2, 0.8)}"/>'
        if d.ninth and d.chance(0.3):
            value = spectrum(d, "radiance", 0.2, 0.8)
        return f'<emitter type="constant">{value}</emitter>'
    sun = d.seventh and d.chance(0.7)
    sky = "sky.hdr" if d.ninth and d.chance(0.4) else "sky.exr"  # the ninth round: Radiance RGBE too
    d.files[sky] = sky_image(d.rng, sun)
    if sky.endswith(".hdr"):
        d.notes.append("r9:envmap-hdr")
    if sun:
        d.notes.append("sun-spot")
    axis = "y" if not (d.wider and d.chance(0.5)) else d.pick(("x", "z"))
    turn = f'<rotate {axis}="1" angle="{d.u(0, 360):.1f}"/>'
    if d.fifth and d.chance(0.6):  # about a random axis, then about y
        a = d.rng.normal(size=3)
        a /= np.linalg.norm(a)
        turn = f'<rotate x="{a[0]:.4f}" y="{a[1]:.4f}" z="{a[2]:.4f}" angle="{d.u(-180, 180):.1f}"/>' + turn
        d.notes.append("env-axis")
    if d.ninth and d.chance(0.3):  # a translation after the turn (it turns no direction: both renderers drop it)
        turn += f'<translate x="{d.u(-5, 5):.3g}" y="{d.u(-5, 5):.3g}" z="{d.u(-5, 5):.3g}"/>'
        d.notes.append("r9:envmap-translate")
    return (
        f'<emitter type="envmap"><string name="filename" value="{sky}"/><float name="scale" value="{d.u(0.5, 1.5) * scale:.3g}"/>'
        f'<transform name="to_world">{turn}</transform></emitter>'
    )


def crop(d: Draft, width: int, height: int) -> str:
    """The eighth round's crop window (half the films at least 48 pixels each way): at least 24×24 pixels, anywhere."""
    if not (d.eighth and min(width, height) >= 48 and d.chance(0.5)):
        return ""
    cw, ch = int(d.rng.integers(24, width - 7)), int(d.rng.integers(24, height - 7))
    x0, y0 = int(d.rng.integers(0, width - cw + 1)), int(d.rng.integers(0, height - ch + 1))
    d.notes.append(f"cam:crop{cw}x{ch}+{x0}+{y0}")
    window = (("crop_offset_x", x0), ("crop_offset_y", y0), ("crop_width", cw), ("crop_height", ch))
    return "".join(f'<integer name="{k}" value="{v}"/>' for k, v in window)


def sensor(d: Draft, spp: int, width: int, height: int) -> str:
    ang, dist, h = d.u(0, 2 * math.pi), d.u(4.5, 6.5), d.u(1.2, 3.5)
    origin = (dist * math.cos(ang), h, dist * math.sin(ang))
    target = (d.u(-0.3, 0.3), d.u(0.2, 0.6), d.u(-0.3, 0.3))
    kind = "thinlens" if d.chance(0.3) else "perspective"
    axis = d.pick(("x", "y", "diagonal", "smaller", "larger"))
    lens = ""
    if kind == "thinlens":
        focus = math.dist(origin, target) * d.u(0.9, 1.1)
        lens = f'<float name="aperture_radius" value="{d.u(0.01, 0.08):.3g}"/><float name="focus_distance" value="{focus:.4g}"/>'
    near = d.u(0.01, 0.5) if not (d.wide and d.chance(0.25)) else math.dist(origin, target) * d.u(0.6, 0.9)
    if near > 1:
        d.notes.append(f"near{near:.2g}")
    up = "0, 1, 0" if not (d.wider and d.chance(0.5)) else _rgb((d.u(-0.5, 0.5), 1.0, d.u(-0.5, 0.5)))
    d.eye = origin
    if d.sixth and d.chance(0.5):  # every filter the importer maps
        filt = d.pick(('<rfilter type="mitchell"/>', '<rfilter type="catmullrom"/>', '<rfilter type="tent"/>', '<rfilter type="lanczos"/>'))
        if "mitchell" in filt and d.chance(0.5):
            filt = f'<rfilter type="mitchell"><float name="B" value="{d.u(0, 1):.3g}"/><float name="C" value="{d.u(0, 1):.3g}"/></rfilter>'
    elif d.wider and d.chance(0.3):
        filt = '<rfilter type="tent"/>'
    elif d.chance(0.5):
        filt = '<rfilter type="box"/>'
    else:
        filt = None
    filt = filt if filt is not None else f'<rfilter type="gaussian"><float name="stddev" value="{d.u(0.3, 0.6):.3g}"/></rfilter>'
    if d.ninth and d.chance(0.4):  # the filters' own parameters: a tent's radius, lanczos' lobes, a gaussian's stddev
        kind_f = d.pick(("tent", "tent", "lanczos", "gaussian"))  # (Mitsuba's box takes no radius: it refuses the scene)
        param = {
            "gaussian": f'<float name="stddev" value="{d.u(0.25, 0.8):.3g}"/>',
            "tent": f'<float name="radius" value="{d.u(0.6, 2.0):.3g}"/>',
            "lanczos": f'<integer name="lobes" value="{int(d.rng.integers(2, 6))}"/>',
        }[kind_f]
        filt = f'<rfilter type="{kind_f}">{param}</rfilter>'
        d.notes.append(f"r9:filter-{kind_f}({param.split(chr(34))[3]})")
    film_extra = ""
    if d.ninth and d.chance(0.3):  # the film's output formats (no pixel changes but a float16's rounding)
        film_extra = f'<string name="pixel_format" value="{d.pick(("rgb", "rgba"))}"/>'
        if d.chance(0.5):
            film_extra += '<string name="component_format" value="float16"/>'
        d.notes.append("r9:film-format")
    count = f'<integer name="sample_count" value="{spp}"/>'
    if d.ninth and d.chance(0.5):  # the sample count through a <default> and $spp
        d.defaults["spp"] = str(spp)
        count = '<integer name="sample_count" value="$spp"/>'
        d.notes.append("r9:$spp")
    far = f'<float name="far_clip" value="{d.u(50, 1000):.4g}"/>' if d.ninth and d.chance(0.3) else ""  # past everything
    sampler = "independent"
    if d.sixth and d.chance(0.6):  # Mitsuba's other samplers (clfarm renders Sobol'): only the noise may change
        sampler = d.pick(("stratified", "multijitter", "orthogonal", "ldsampler"))
        d.notes.append(f"sampler:{sampler}")
    d.notes.append(f"{kind}/{axis}/{filt.split(chr(34))[1]}" + ("/roll" if up != "0, 1, 0" else ""))
    if d.fifth and d.chance(0.2):  # an orthographic camera: its to_world's scale is the film's half width
        half = d.u(1.5, 3.0)
        d.notes[-1] = "orthographic/" + d.notes[-1].split("/", 1)[1]
        return (
            f'<sensor type="orthographic"><float name="near_clip" value="{min(near, 1.0):.3g}"/>{far}'
            f'<transform name="to_world"><scale x="{half:.3g}" y="{half:.3g}"/>'
            f'<lookat origin="{_rgb(origin)}" target="{_rgb(target)}" up="{up}"/></transform>'
            f'<sampler type="{sampler}">{count}<integer name="seed" value="$seed"/></sampler>'
            f'<film type="hdrfilm"><integer name="width" value="{width}"/><integer name="height" value="{height}"/>'
            f"{crop(d, width, height)}{film_extra}{filt}</film></sensor>"
        )
    if d.seventh and kind == "perspective" and d.chance(0.5):  # a shift lens (Mitsuba's thinlens refuses one)
        ox, oy = d.u(-0.3, 0.3), d.u(-0.3, 0.3)
        lens += f'<float name="principal_point_offset_x" value="{ox:.3g}"/><float name="principal_point_offset_y" value="{oy:.3g}"/>'
        d.notes.append(f"ppo({ox:.2g},{oy:.2g})")
    fov = f'<float name="fov" value="{d.u(35, 60):.3g}"/><string name="fov_axis" value="{axis}"/>'
    if d.eighth and d.chance(0.35):  # Mitsuba's focal_length (a 36x24 mm film's diagonal), in place of fov
        f = d.u(28, 70)
        fov = f'<string name="focal_length" value="{f:.3g}mm"/>'
        d.notes.append(f"cam:focal{f:.0f}mm")
    return (
        f'<sensor type="{kind}">{fov}'
        f'<float name="near_clip" value="{near:.3g}"/>{far}{lens}'
        f'<transform name="to_world"><lookat origin="{_rgb(origin)}" target="{_rgb(target)}" up="{up}"/></transform>'
        f'<sampler type="{sampler}">{count}<integer name="seed" value="$seed"/></sampler>'
        f'<film type="hdrfilm"><integer name="width" value="{width}"/><integer name="height" value="{height}"/>'
        f"{crop(d, width, height)}{film_extra}{filt}</film></sensor>"
    )


def generate(seed: int, spp: int) -> Draft:
    """Scene ``seed``: the XML (``draft.parts`` joined by `xml_text`) and the files it names."""
    d = Draft(
        np.random.default_rng(seed),
        wide=seed >= 2000,
        wider=seed >= 3000,
        widest=seed >= 4000,
        fifth=seed >= 5000,
        sixth=seed >= 6000,
        seventh=seed >= 7000,
        eighth=seed >= 8000,
        ninth=seed >= 9000,
    )
    films = ((64, 64), (96, 64)) if not d.fifth else ((64, 64), (96, 64), (64, 96), (80, 48))
    if d.sixth:  # tiny and 1:3 films too
        films += ((17, 9), (24, 72), (72, 24))
    width, height = d.pick(films)
    depths = (2, 3, 4, 6, 8, 8, 12) if not d.wide else (1, 2, 3, 5, 8, 12, -1) if not d.fifth else (1, 2, 2, 5, 8, -1, -1)
    depth = d.pick(depths if not d.sixth else (1, 2, 3, 3, 5, 8, -1))
    rr = d.pick((1, 3, 5, 5, 100) if not d.sixth else (1, 1, 2, 3, 5, 100))
    hide = d.sixth and d.chance(0.15)
    d.notes.append(f"depth{depth}/rr{rr}" + ("/hide_emitters" if hide else ""))
    hidden = '<boolean name="hide_emitters" value="true"/>' if hide else ""
    if d.eighth and d.chance(0.4):  # Mitsuba's direct integrator (the importer: the path tracer at max_depth 2)
        samples = "".join(
            f'<integer name="{k}" value="{int(d.rng.integers(1, 4))}"/>' for k in ("emitter_samples", "bsdf_samples") if d.chance(0.3)
        )
        d.notes[-1] = "int:direct" + ("/hide_emitters" if hide else "") + ("/samples" if samples else "")
        d.parts.append(f'<integrator type="direct">{samples}{hidden}</integrator>')
    elif d.ninth and not hide and d.chance(0.25):  # a path or direct integrator with Mitsuba's defaults (no properties)
        kind = "path" if d.chance(0.5) else "direct"  # (none at all: Mitsuba 3.9.1's mi.render refuses the scene)
        d.parts.append(f'<integrator type="{kind}"/>')
        d.notes[-1] = f"r9:int-{kind}-default"
    else:
        d.parts.append(
            f'<integrator type="path"><integer name="max_depth" value="{depth}"/><integer name="rr_depth" value="{rr}"/>'
            f"{hidden}</integrator>"
        )
    d.parts.append(sensor(d, spp, width, height))
    floor = f'<rgb name="reflectance" value="{_colour(d, 0.3, 0.8)}"/>' if d.chance(0.6) else texture(d, "reflectance")
    floor_shape = (
        '<shape type="rectangle"><transform name="to_world"><scale value="3"/><rotate x="1" angle="-90"/></transform>'
        f'<bsdf type="diffuse">{floor}</bsdf></shape>'
    )
    if d.ninth and floor.startswith("<rgb") and d.chance(0.3):  # the floor in an included file, its colour a $name
        d.defaults["floor_colour"] = floor.split('value="')[1].split('"')[0]
        floor_shape = floor_shape.replace(d.defaults["floor_colour"], "$floor_colour")
        d.files["floor.xml"] = f'<scene version="3.0.0">\n    {floor_shape}\n</scene>\n'.encode()
        floor_shape = '<include filename="floor.xml"/>'
        d.notes.append("r9:include-floor")
    d.parts.append(floor_shape)
    if d.ninth and d.chance(0.4):  # a top-level checkerboard, referenced by id (`bsdf`'s diffuse reflectances)
        d.shared_texture = True
        d.parts.append(
            f'<texture type="checkerboard" id="checks"><rgb name="color0" value="{_colour(d)}"/><rgb name="color1" value="{_colour(d)}"/>'
            f'<transform name="to_uv"><scale x="{int(d.rng.integers(2, 6))}" y="{int(d.rng.integers(2, 6))}"/></transform></texture>'
        )
    if d.wider and d.chance(0.5):  # one material by id, referenced by some shapes
        d.files["shared"] = b""  # a marker, not a file (write_scene skips it)
        kind = d.pick(("diffuse", "roughplastic", "roughconductor"))
        inner = {
            "diffuse": f'<rgb name="reflectance" value="{_colour(d)}"/>',
            "roughplastic": f'<rgb name="diffuse_reflectance" value="{_colour(d)}"/><float name="alpha" value="{d.u(0.1, 0.4):.3g}"/>',
            "roughconductor": f'<string name="material" value="{d.pick(PRESETS)}"/><float name="alpha" value="{d.u(0.1, 0.4):.3g}"/>',
        }[kind]
        d.parts.append(f'<bsdf type="{kind}" id="shared">{inner}</bsdf>')
        d.notes.append(f"shared:{kind}")
    for _ in range(int(d.rng.integers(2, 5))):
        size = d.u(0.3, 0.6)
        d.parts.append(shape(d, (d.u(-1.3, 1.3), size * d.u(0.8, 1.6), d.u(-1.3, 1.3)), size))
    if d.sixth and d.chance(0.4):  # a light inside glass
        size = d.u(0.35, 0.6)
        d.parts.append(glass_with_light(d, (d.u(-1.3, 1.3), size * d.u(1.0, 1.6), d.u(-1.3, 1.3)), size))
    if d.sixth and d.chance(0.3):  # a rectangle emitter seen edge-on
        d.parts.append(edge_on_emitter(d, (d.u(-1, 1), d.u(0.5, 1.2), d.u(-1, 1)), d.u(0.4, 0.8)))
    emitters = ("area", "area", "point", "spot", "directional", "constant", "envmap")
    first = d.pick(emitters if not d.seventh else ("area", "area", "spot", "spot", "envmap", "envmap", "point"))
    lights_from = len(d.parts)  # the emitters' parts start here (the ninth round may move them into included files)
    d.parts.append(emitter(d, first))
    if d.widest:  # two to four emitters of different kinds (at most one of constant and envmap)
        rest = [e for e in dict.fromkeys(emitters) if e != first and not (e in ("constant", "envmap") and first in ("constant", "envmap"))]
        d.rng.shuffle(rest)
        picked = [e for e in rest if e not in ("constant", "envmap")][: int(d.rng.integers(1, 4))]
        if d.fifth and d.chance(0.4):  # directional, point and spot at once
            picked = [e for e in ("directional", "point", "spot") if e != first]
        if d.sixth and first not in ("constant", "envmap") and d.chance(0.35):  # a sky: constant + a sun-like directional
            picked = ["constant"] + (["directional"] if first != "directional" else [])
            d.notes.append("sky+sun")
        for kind in picked:
            d.parts.append(emitter(d, kind))
    elif d.chance(0.5):
        second = d.pick([e for e in emitters if e != first and not (e in ("constant", "envmap") and first in ("constant", "envmap"))])
        d.parts.append(emitter(d, second))
    if d.ninth and d.chance(0.35):  # the emitters in lights.xml, the last of two or more in more.xml included from it
        lights = d.parts[lights_from:]
        del d.parts[lights_from:]
        if len(lights) > 1 and d.chance(0.5):
            d.files["more.xml"] = f'<scene version="3.0.0">\n    {lights.pop()}\n</scene>\n'.encode()
            lights.append('<include filename="more.xml"/>')
            d.notes.append("r9:include-nested")
        d.files["lights.xml"] = ('<scene version="3.0.0">\n    ' + "\n    ".join(lights) + "\n</scene>\n").encode()
        d.parts.append('<include filename="lights.xml"/>')
        d.notes.append("r9:include-lights")
    return d


def xml_text(d: Draft) -> str:
    body = "\n    ".join(d.parts)
    defaults = "".join(f'<default name="{k}" value="{v}"/>\n    ' for k, v in d.defaults.items())
    return f'<scene version="3.0.0">\n    <default name="seed" value="0"/>\n    {defaults}{body}\n</scene>\n'


def write_scene(d: Draft, folder: Path) -> Path:
    import OpenImageIO as oiio

    folder.mkdir(parents=True, exist_ok=True)
    for name, data in d.files.items():
        if name == "shared":
            continue
        if isinstance(data, bytes):
            (folder / name).write_bytes(data)
            continue
        img = data
        if name.endswith(".png"):
            img = np.clip(img, 0, 1) ** (1 / 2.2)  # roughly sRGB-encoded; both renderers decode the same bytes
            spec = oiio.ImageSpec(img.shape[1], img.shape[0], 3, oiio.UINT8)
            out = oiio.ImageOutput.create(str(folder / name))
            out.open(str(folder / name), spec)
            out.write_image((img * 255 + 0.5).astype(np.uint8))
        else:
            spec = oiio.ImageSpec(img.shape[1], img.shape[0], 3, oiio.FLOAT)
            out = oiio.ImageOutput.create(str(folder / name))
            out.open(str(folder / name), spec)
            out.write_image(img)
        out.close()
    path = folder / "scene.xml"
    path.write_text(xml_text(d))
    return path


# ---------------------------------------------------------------- renders and comparison


def render_mitsuba(path: Path, spp: int, seed: int, variant: str) -> np.ndarray:
    import mitsuba as mi

    mi.set_variant(variant)
    scene = mi.load_file(str(path))
    return np.array(mi.render(scene, spp=spp, seed=seed), dtype=np.float64)[..., :3]


def render_ours(path: Path, spp: int, seed: int, folder: Path) -> tuple[np.ndarray, list[str]]:
    from service.importers import Options, import_path, write_imported
    from service.scene import validate_scene
    from worker.assets import AssetSource
    from worker.render import render_frame

    result, source = import_path(path, options=Options(spp=spp, defines={"seed": str(seed)}))
    write_imported(result, source, folder / "scene.json")
    image, _ = render_frame(validate_scene(result.scene), AssetSource(base_dir=folder))
    return image.rgba[..., :3].astype(np.float64), list(result.warnings)


def _blocks(a: np.ndarray, k: int = 8) -> np.ndarray:
    """The means of k×k blocks, the last row and column of blocks as wide as the image leaves them (a 28-pixel crop's
    last 4 columns are a block too: round 8's 8043 held all its light there, and blocks cut at 24 saw a black image)."""
    h, w, c = a.shape
    hb, wb = -(-h // k), -(-w // k)
    padded = np.full((hb * k, wb * k, c), np.nan)
    padded[:h, :w] = a
    return np.nanmean(padded.reshape(hb, k, wb, k, c), axis=(1, 3))


def _block_weights(shape: tuple[int, ...], k: int = 8) -> np.ndarray:
    """(blocks_y, blocks_x, 1): each block's share of the image's pixels (the image mean is their weighted sum)."""
    h, w = shape[:2]
    rows = np.minimum(k, h - k * np.arange(-(-h // k)))
    cols = np.minimum(k, w - k * np.arange(-(-w // k)))
    return (rows[:, None] * cols[None, :] / (h * w))[..., None]


def compare(ours: list[np.ndarray], theirs: list[np.ndarray]) -> dict:
    """Means and 8×8 blocks of the two-seed averages, against the seed-to-seed noise of each renderer.

    With d = seed 0 − seed 1, the average of two seeds has variance var(d)/4, so (ours − Mitsuba) of the averages
    has variance (var(d_ours) + var(d_mitsuba))/4: `blocks_ratio` is the rms of the blocks' (ours − Mitsuba) over
    that noise (≈ 1 when they agree), `mean_sigma` the channel means' difference in its standard deviations."""
    o, m = (ours[0] + ours[1]) / 2, (theirs[0] + theirs[1]) / 2
    bo, bm = _blocks(o), _blocks(m)
    do, dm = _blocks(ours[0] - ours[1]), _blocks(theirs[0] - theirs[1])
    soft = 0.05 * max(float(m.mean()), 1e-3)  # the softening of relative block errors, 5 % of the image's level
    rel = lambda x: x / (bm + soft)  # noqa: E731
    noise = np.sqrt((rel(do) ** 2 + rel(dm) ** 2).mean() / 4)
    err = np.sqrt((rel(bo - bm) ** 2).mean())
    share = _block_weights(o.shape)
    mo, mm = o.mean(axis=(0, 1)), m.mean(axis=(0, 1))
    sigma = np.sqrt((share**2 * (do**2 + dm**2) / 4).sum(axis=(0, 1)))  # the image mean's, from the blocks' noise
    return {
        "means_ours": mo.tolist(),
        "means_mitsuba": mm.tolist(),
        "means_ratio": np.where((mo < 1e-9) & (mm < 1e-9), 1.0, mo / np.maximum(mm, 1e-9)).tolist(),  # both black: agree
        "mean_sigma": (np.abs(mo - mm) / np.maximum(sigma, 1e-9)).tolist(),
        "blocks_rel_rms": float(err),
        "blocks_noise_rms": float(noise),
        "blocks_ratio": float(err / max(noise, 1e-9)),
        "worst_block": float(np.abs(rel(bo - bm)).max()),
        "noise_ours_rel": float(np.sqrt((rel(do) ** 2).mean())),
        "noise_mitsuba_rel": float(np.sqrt((rel(dm) ** 2).mean())),
    }


def flagged(c: dict) -> bool:
    means = any(abs(r - 1) > 0.005 and s > 5 for r, s in zip(c["means_ratio"], c["mean_sigma"], strict=True))
    return means or c["blocks_ratio"] > 2.5


def run_one(index: int, seed: int, args) -> dict:
    folder = Path(args.out) / f"fuzz_{index:04d}"
    d = generate(seed, args.spp)
    path = write_scene(d, folder)
    t0 = time.perf_counter()
    theirs = [render_mitsuba(path, args.spp, s, args.variant) for s in MITSUBA_SEEDS]
    t1 = time.perf_counter()
    ours, warnings = [], []
    for s in (0, 1):
        img, warnings = render_ours(path, args.spp, s, folder / f"clfarm_{s}")
        ours.append(img)
    t2 = time.perf_counter()
    _write_exr(folder / "mitsuba.exr", (theirs[0] + theirs[1]) / 2)
    _write_exr(folder / "clfarm.exr", (ours[0] + ours[1]) / 2)
    c = compare(ours, theirs)
    c.update(index=index, seed=seed, notes=d.notes, warnings=warnings, mitsuba_s=t1 - t0, clfarm_s=t2 - t1, flag=flagged(c))
    return c


def _write_exr(path: Path, img: np.ndarray) -> None:
    import OpenImageIO as oiio

    spec = oiio.ImageSpec(img.shape[1], img.shape[0], 3, oiio.FLOAT)
    out = oiio.ImageOutput.create(str(path))
    out.open(str(path), spec)
    out.write_image(img.astype(np.float32))
    out.close()


def line(c: dict) -> str:
    ratio = "/".join(f"{r:.4f}" for r in c["means_ratio"])
    sig = "/".join(f"{s:.1f}" for s in c["mean_sigma"])
    return (
        f"{'FLAG' if c['flag'] else 'ok  '} #{c['index']:3d} seed {c['seed']}: means {ratio} ({sig} σ), "
        f"blocks {c['blocks_rel_rms']:.4f} vs noise {c['blocks_noise_rms']:.4f} (×{c['blocks_ratio']:.2f}), "
        f"worst {c['worst_block']:.3f}; {' '.join(c['notes'])}" + (f"; warnings: {c['warnings']}" if c["warnings"] else "")
    )


def summary(results: list[dict]) -> str:
    """A markdown table of one run's results.json: every channel's mean ratio and the blocks' error over noise."""
    ok = [c for c in results if "error" not in c]
    both_black = [max(c["means_ours"] + c["means_mitsuba"]) < 1e-9 for c in ok]  # depth 1, no emitter in view
    ratios = np.array([[1.0] * 3 if black else c["means_ratio"] for c, black in zip(ok, both_black, strict=True)])
    blocks = np.array([c["blocks_ratio"] for c in ok])
    means_off = sum(flagged(dict(c, means_ratio=r.tolist(), blocks_ratio=0.0)) for c, r in zip(ok, ratios, strict=True))
    worst = (ratios.ravel() - 1)[np.abs(ratios.ravel() - 1).argmax()]
    rows = [
        "| scenes | rendered | flagged | mean ratio, median (worst) | means off | blocks / noise, median (worst) | blocks off |",
        "|---|---|---|---|---|---|---|",
        f"| {len(results)} | {len(ok)} | {sum(bool(c['flag']) for c in results)} | {np.median(ratios):.4f} "
        f"({1 + worst:.4f}) | "
        f"{means_off} | {np.median(blocks):.2f} ({blocks.max():.2f}) | {int((blocks > 2.5).sum())} |",
    ]
    return "\n".join(rows)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--count", type=int, default=20)
    ap.add_argument("--seed", type=int, default=1000)
    ap.add_argument("--out", default="/tmp/clfarm-fuzz")
    ap.add_argument("--spp", type=int, default=256)
    ap.add_argument(
        "--variant",
        default="scalar_rgb",
        help="scalar_rgb (its tent, gaussian and mitchell filters are 31-step tables: edges a little blurrier, 5004) or llvm_ad_rgb",
    )
    ap.add_argument("--only", default=None, help="indices to run, comma separated")
    ap.add_argument("--summarize", action="store_true", help="print the table of DIR/results.json and stop")
    args = ap.parse_args()
    if args.summarize:
        print(summary(json.loads((Path(args.out) / "results.json").read_text())))
        return
    if args.variant.startswith("llvm"):
        os.environ.setdefault("DRJIT_LIBLLVM_PATH", "/usr/lib/x86_64-linux-gnu/libLLVM.so.19.1")
    indices = [int(i) for i in args.only.split(",")] if args.only else list(range(args.count))
    results = []
    for i in indices:
        try:
            c = run_one(i, args.seed + i, args)
        except Exception as e:  # a refused import or a Mitsuba error is a finding too: report it, go on
            c = {"index": i, "seed": args.seed + i, "error": f"{type(e).__name__}: {e}", "flag": True}
            print(f"ERR  #{i:3d} seed {args.seed + i}: {c['error']}", flush=True)
        else:
            print(line(c), flush=True)
        results.append(c)
    out = Path(args.out) / "results.json"
    out.write_text(json.dumps(results, indent=1))
    print(f"{sum(bool(c['flag']) for c in results)} of {len(results)} flagged; {out}")


if __name__ == "__main__":
    main()
