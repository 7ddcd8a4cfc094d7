"""Flow thresholds that mean the same camera motion at every working size.

DROID and IG-SLAM state their flow thresholds (motion filter, keyframe redundancy, proximity
edges) in pixels of the 1/8 grid of the working image they run at, 512×384 for TUM and EuRoC.
The same camera motion moves a grid pixel k times farther on a grid k times larger, so a flow
measured on an h × w grid is expressed here in grid pixels of that official 64 × 48 grid
(scaled by the ratio of the grid diagonals) before it is compared with a threshold. The
official threshold values then work at 160×120, 320×240, 640×480 and 1200×680 alike.
"""

from __future__ import annotations

import math

OFFICIAL_GRID = (48, 64)  # h × w of the 1/8 grid of a 512×384 working image


def official_scale(h: int, w: int) -> float:
    """Factor taking a flow in pixels of an h × w grid to pixels of the official grid."""
    return math.hypot(*OFFICIAL_GRID) / math.hypot(h, w)
