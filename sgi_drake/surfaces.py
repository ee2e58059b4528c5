"""The paper's two surfaces, kept under their old module name.

The shapes now live in ``sgi_drake.objects.analytic`` (with the ellipsoid, capsule and
rounded box) and the charts in ``sgi_drake.objects.charts``; ``surface_frames`` is
``chart_frames`` with one surface for every contact.
"""

from __future__ import annotations

import numpy as np

from .objects.analytic import Cylinder, Sphere
from .objects.charts import chart_frames

__all__ = ["Cylinder", "Sphere", "surface_frames"]


def surface_frames(surface, uv) -> tuple[np.ndarray, np.ndarray]:
    """Contact positions (nc, 3) and frames (nc, 3, 3) for coordinates ``uv`` (nc, 2)."""
    return chart_frames((surface,) * len(uv), uv)
