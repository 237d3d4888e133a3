"""The film's device codes: reconstruction filter types and the splat table's shape.

The scene contract (service/scene/film.py) names the filter types; the worker maps
them to these codes (worker/film.py: filter_params) and kernels/film/filters.cl
switches on them. `SPLAT` sizes the per-pixel weight table of kernels/film/splat.cl
(filters whose margin ceil(radius) is at most SPLAT_TABLE_MAX_MARGIN take it).
"""

from __future__ import annotations

from .records import Constants

FILTER_CODES = {"box": 0, "tent": 1, "gaussian": 2, "mitchell": 3, "lanczos": 4}

CODES = Constants({f"FILTER_{t.upper()}": c for t, c in FILTER_CODES.items()}, "reconstruction filter types")
SPLAT = Constants({"SPLAT_TABLE_MAX_MARGIN": 3, "SPLAT_CHANNELS": 5}, "splat table: largest margin, channels (r, g, b, coverage, weight)")

FAMILY = (CODES, SPLAT)
