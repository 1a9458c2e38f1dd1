"""Lane lines and road edges for the timeline's road view, from the site's lane layout and the log.

The NGSIM documents give which lanes exist and which are neighbours (:mod:`loganalytics.io.sites`)
but no lane widths or offsets, so the geometry is read off the log itself: a lane's centre is
the median lateral position ``y`` of the vehicles the log puts in it. A lane line is drawn midway
between two neighbouring lanes (neighbours by the site's adjacency, or ids differing by one when
the site is unknown); the road edges lie half a lane spacing (the median distance between
neighbouring centres) beyond the outermost centres. Lines run over the log's x extent.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import polars as pl

DEFAULT_LANE_WIDTH = 3.66  # m (12 ft, the US Interstate standard), used when the log has a single lane
MIN_ROWS_PER_LANE = 20  # a lane id seen on fewer agent rows is not drawn (a stray label, not a lane)


@dataclasses.dataclass(frozen=True)
class RoadLayout:
    """Lane centres (lane id -> y, m), lane lines and the two road edges (y, m), over ``x_range`` (m)."""

    centres: dict[int, float]
    lane_lines: list[float]
    edges: tuple[float, float]
    x_range: tuple[float, float]

    def strips(self, which: str) -> np.ndarray:
        """(K, 2, 2) line strips in the viewer's frame (x, -y) for ``"lane_lines"`` or ``"edges"``."""
        ys = self.lane_lines if which == "lane_lines" else list(self.edges)
        x0, x1 = self.x_range
        return np.array([[[x0, -y], [x1, -y]] for y in ys], dtype=np.float64).reshape(-1, 2, 2)


def road_layout(agents: pl.DataFrame, adjacent: frozenset[tuple[int, int]] | None = None,
                margin_m: float = 10.0) -> RoadLayout | None:
    """The layout of the lanes in ``agents`` (columns ``x``, ``y``, ``lane``); None without lane ids.

    ``adjacent``: ordered lane pairs that are neighbours (:func:`loganalytics.io.sites.adjacent_pairs`);
    None: ids differing by one.
    """
    if agents.height == 0 or "lane" not in agents.columns:
        return None
    per_lane = (agents.filter(pl.col("lane").is_not_null()).group_by("lane")
                .agg(pl.col("y").median().alias("y"), pl.len().alias("n"))
                .filter(pl.col("n") >= MIN_ROWS_PER_LANE).sort("y", descending=True))  # left (y up) first
    if per_lane.height == 0:
        return None
    lanes, centres = per_lane["lane"].to_list(), per_lane["y"].to_list()

    def neighbours(a: int, b: int) -> bool:
        return (a, b) in adjacent if adjacent is not None else abs(a - b) == 1

    gaps = [centres[k] - centres[k + 1] for k in range(len(lanes) - 1) if neighbours(lanes[k], lanes[k + 1])]
    width = float(np.median(gaps)) if gaps else DEFAULT_LANE_WIDTH
    lines = [0.5 * (centres[k] + centres[k + 1]) for k in range(len(lanes) - 1) if neighbours(lanes[k], lanes[k + 1])]
    x = agents["x"]
    return RoadLayout(centres=dict(zip(lanes, centres, strict=True)), lane_lines=lines,
                      edges=(centres[0] + 0.5 * width, centres[-1] - 0.5 * width),
                      x_range=(float(x.min()) - margin_m, float(x.max()) + margin_m))


__all__ = ["DEFAULT_LANE_WIDTH", "RoadLayout", "road_layout"]
