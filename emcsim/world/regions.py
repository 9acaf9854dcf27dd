"""High-cost regions: icy roads and mud (paper II-B2, IV-C, V-B3).

A region is an axis-aligned box of a kind. Inside an icy region the car moves with the
faster library's dynamics, inside mud with the slower one (the paper's "two motion-primitive
libraries at higher and lower speeds"), and each step inside adds the kind's penalty to the
true per-step cost (the extra-penalty feature). The default puts two regions of the
scenario's kind on the reference path, centred at 1/3 and 2/3 of its arc length, squares of
side ``size`` that cover the path there; users can place their own boxes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely

from emcsim.config import SensingConfig
from emcsim.world.reference import ReferencePath

__all__ = ["KIND_IDS", "Region", "default_regions", "region_raster", "scenario_regions"]

#: Raster ids of the kinds; 0 is ordinary road.
KIND_IDS = {"icy": 1, "mud": 2}


@dataclass(frozen=True)
class Region:
    """A high-cost region.

    Attributes
    ----------
    kind : str
        ``"icy"`` or ``"mud"``.
    box : tuple of float
        ``(xmin, ymin, xmax, ymax)`` in map units.
    """

    kind: str
    box: tuple[float, float, float, float]

    @property
    def polygon(self) -> shapely.Polygon:
        """The region as a shapely polygon."""
        return shapely.box(*self.box)


def default_regions(reference: ReferencePath, kind: str, size: float,
                    fractions: tuple[float, ...]) -> list[Region]:
    """Squares of side ``size`` centred on the reference path at the given arc fractions."""
    out = []
    for f in fractions:
        i = int(np.searchsorted(reference.cumlen, f * reference.length))
        i = min(i, len(reference.points) - 1)
        cx, cy = reference.points[i]
        h = size / 2
        box = (max(cx - h, 0.0), max(cy - h, 0.0), min(cx + h, 1.0), min(cy + h, 1.0))
        out.append(Region(kind, tuple(float(v) for v in box)))
    return out


def region_raster(regions: list[Region], resolution: int) -> np.ndarray:
    """Region ids at cell centres, shape (R, R) int8, indexed ``[iy, ix]`` like the SDF.

    Where regions overlap, the later one wins.
    """
    r = resolution
    c = (np.arange(r) + 0.5) / r
    x, y = np.meshgrid(c, c)
    out = np.zeros((r, r), dtype=np.int8)
    for reg in regions:
        b = reg.box
        out[(x >= b[0]) & (x <= b[2]) & (y >= b[1]) & (y <= b[3])] = KIND_IDS[reg.kind]
    return out


def scenario_regions(cfg: SensingConfig, reference: ReferencePath) -> list[Region]:
    """The true regions of a scenario: custom boxes if given, else the default two."""
    if cfg.kind == "none":
        return []
    if cfg.boxes:
        b = np.array(cfg.boxes).reshape(-1, 4)
        return [Region(cfg.kind, tuple(float(v) for v in row)) for row in b]
    return default_regions(reference, cfg.kind, cfg.region_size, cfg.fractions)
