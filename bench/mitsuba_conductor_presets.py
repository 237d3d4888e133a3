"""Write Mitsuba 3's conductor presets and their reflectance to ``tests/data/conductor-presets-mitsuba.json``.

``python -m bench.mitsuba_conductor_presets`` loads Mitsuba's ``conductor`` BSDF
(variant scalar_rgb) for every named ``material`` it ships, reads the complex
index (eta, k) per RGB channel that it uses (``mi.traverse``), and evaluates
the BSDF itself: the weight of a sample of a smooth conductor is its Fresnel
reflectance, recorded at several incident angles. tests/test_conductor_presets.py
compares service/scene/conductor_presets.py and the device's conductor Fresnel
against this table, without needing Mitsuba. Needs the ``bench`` extra.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

# Mitsuba 3's named conductors (src/bsdfs/conductor.cpp, "material" parameter; 'none' left out).
MITSUBA_MATERIALS = (
    "a-C Ag Al AlAs AlSb Au Be Cr CsI Cu Cu2O CuO d-C Hg HgTe Ir K Li MgO Mo Na_palik Nb Ni_palik Rh Se SiC SnTe Ta Te "
    "ThF4 TiC TiN TiO2 VC V_palik VN W"
).split()
ANGLES_DEG = (0.0, 30.0, 60.0, 75.0, 85.0)


def measure() -> dict:
    import mitsuba as mi

    mi.set_variant("scalar_rgb")
    out: dict = {"mitsuba": mi.__version__, "variant": "scalar_rgb", "angles_deg": list(ANGLES_DEG), "materials": {}}
    for name in MITSUBA_MATERIALS:
        bsdf = mi.load_dict({"type": "conductor", "material": name})
        params = mi.traverse(bsdf)
        eta = [float(params["eta.value"][i]) for i in range(3)]
        k = [float(params["k.value"][i]) for i in range(3)]
        reflectance = []
        for a in ANGLES_DEG:
            t = math.radians(a)
            si = mi.SurfaceInteraction3f()
            si.wi = mi.Vector3f(math.sin(t), 0.0, math.cos(t))
            si.n = mi.Normal3f(0, 0, 1)
            si.sh_frame = mi.Frame3f(mi.Vector3f(0, 0, 1))
            _, weight = bsdf.sample(mi.BSDFContext(), si, 0.5, mi.Point2f(0.5, 0.5))
            reflectance.append([float(weight[i]) for i in range(3)])
        out["materials"][name] = {"eta": eta, "k": k, "reflectance": reflectance}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-o", "--output", default="tests/data/conductor-presets-mitsuba.json")
    args = ap.parse_args()
    table = measure()
    Path(args.output).write_text(json.dumps(table, indent=1) + "\n")
    print(f"wrote {len(table['materials'])} presets to {args.output}")


if __name__ == "__main__":
    main()
