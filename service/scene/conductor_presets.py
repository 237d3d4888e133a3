"""Named conductors: the complex index of refraction eta + i k per RGB channel (R, G, B).

Users name these in a scene (``"material": "Au"``), so they are contract-side
data: plain numbers and a lookup, importing nothing of ours.

Source: Mitsuba 3 (3.9.1, variant scalar_rgb), the values its ``conductor``
and ``roughconductor`` plugins use for their ``material`` parameter
(src/bsdfs/conductor.cpp: measured spectral data, reduced to RGB by Mitsuba's
spectral upsampling, negative components clamped to 0). They were read with
``mi.traverse`` by bench/mitsuba_conductor_presets.py, which also stores
Mitsuba's own reflectance of each at several angles in
tests/data/conductor-presets-mitsuba.json (tests/test_conductor_presets.py
checks both). The outside medium is vacuum (index 1).

Mitsuba's Palik-data names (``Ni_palik``, ``Na_palik``, ``V_palik``) are also
reachable by the element symbol (``Ni``, ``Na``, ``V``). Mitsuba 3 has no
iron (Fe), titanium (Ti) or platinum (Pt) preset, so there is none here: a
value from another source would not match a Mitsuba render.
"""

from __future__ import annotations

RGB = tuple[float, float, float]

# name -> (eta, k), each (R, G, B)
PRESETS: dict[str, tuple[RGB, RGB]] = {
    "a-C": ((2.944046, 2.227136, 1.968162), (0.8874649, 0.7992985, 0.81529)),
    "Ag": ((0.1552762, 0.116728, 0.1383876), (4.828354, 3.122222, 2.146901)),
    "Al": ((1.657501, 0.8804047, 0.5212445), (9.223811, 6.269502, 4.837004)),
    "AlAs": ((3.605296, 3.232938, 2.216319), (0.0006794373, 0, 0.007512709)),
    "AlSb": ((0, 4.139375, 4.669254), (0, 0.09400908, 1.30057)),
    "Au": ((0.143036, 0.3753071, 1.442045), (3.982997, 2.385556, 1.603359)),
    "Be": ((4.185012, 3.185029, 2.784061), (3.835466, 3.010122, 2.868994)),
    "Cr": ((4.369668, 2.916505, 1.654905), (5.206547, 4.231306, 3.754699)),
    "CsI": ((2.1449, 1.702319, 1.662427), (0, 0, 0)),
    "Cu": ((0.2010055, 0.9237495, 1.102215), (3.913262, 2.453045, 2.14209)),
    "Cu2O": ((3.551773, 2.94987, 2.751875), (0.114207, 0.1938969, 0.6061339)),
    "CuO": ((3.247541, 2.447805, 2.21022), (0.5210896, 0.5700307, 0.7221789)),
    "d-C": ((2.70872, 2.318826, 2.228898), (0, 0, 0)),
    "Hg": ((2.398939, 1.440028, 0.9095704), (6.327587, 4.371925, 3.421764)),
    "HgTe": ((4.77904, 3.231196, 2.659901), (1.631613, 1.58081, 1.729287)),
    "Ir": ((3.0863, 2.082191, 1.617915), (5.592153, 4.067088, 3.267312)),
    "K": ((0.06404319, 0.04640977, 0.03818491), (2.1042, 1.34894, 0.9131259)),
    "Li": ((0.2657909, 0.1956183, 0.2209486), (3.540155, 2.311123, 1.668607)),
    "MgO": ((2.089584, 1.650723, 1.594879), (4.332695e-12, 0, 2.498646e-11)),
    "Mo": ((4.483974, 3.525131, 2.77631), (4.111437, 3.420827, 3.150607)),
    "Na_palik": ((0.06026936, 0.05614095, 0.06198843), (3.179273, 2.11249, 1.579041)),
    "Nb": ((3.420074, 2.790093, 2.395629), (3.441395, 2.737666, 2.579746)),
    "Ni_palik": ((2.367305, 1.663373, 1.467078), (4.498812, 3.050153, 2.345439)),
    "Rh": ((2.585793, 1.860216, 1.554263), (6.78226, 4.702987, 3.976073)),
    "Se": ((4.058311, 2.842935, 2.820853), (0.7540495, 0.6384435, 0.5218076)),
    "SiC": ((3.172342, 2.525972, 2.479371), (7.537664e-07, 0, 1.019253e-05)),
    "SnTe": ((4.52425, 1.981645, 1.281591), (0, 0, 0)),
    "Ta": ((2.062721, 2.392939, 2.627929), (2.40836, 1.741486, 1.947028)),
    "Te": ((7.390234, 4.482105, 2.637106), (3.256022, 3.527059, 3.292054)),
    "ThF4": ((1.830714, 1.442229, 1.387648), (0, 0, 0)),
    "TiC": ((3.700528, 2.837422, 2.582287), (3.265635, 2.351589, 2.172791)),
    "TiN": ((1.64845, 1.150516, 1.379823), (3.368328, 1.943498, 1.102068)),
    "TiO2": ((3.45661, 2.801736, 2.905175), (0.0001052648, 0, 0.0006528865)),
    "VC": ((3.657566, 2.752736, 2.532672), (3.068301, 2.198687, 1.963193)),
    "V_palik": ((4.277582, 3.512949, 2.761071), (3.491301, 2.889455, 3.111522)),
    "VN": ((2.865602, 2.119189, 1.940091), (3.032243, 2.056116, 1.616306)),
    "W": ((4.370817, 3.300246, 2.998407), (3.500641, 2.604874, 2.273233)),
}

ALIASES: dict[str, str] = {"Ni": "Ni_palik", "Na": "Na_palik", "V": "V_palik"}


def names() -> list[str]:
    """Every accepted preset name (aliases included), sorted."""
    return sorted([*PRESETS, *ALIASES])


def conductor_preset(name: str) -> tuple[RGB, RGB]:
    """(eta, k) of the named conductor; KeyError naming the choices if unknown."""
    key = ALIASES.get(name, name)
    try:
        return PRESETS[key]
    except KeyError:
        raise KeyError(f"unknown conductor preset {name!r}: one of {', '.join(names())}") from None
