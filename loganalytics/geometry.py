"""Which pairs the tables' collision ellipse does not describe: vehicles much larger than it assumes.

Every value table uses one target set, the ellipse ``(dx/a)^2 + (dy/b)^2 < 1`` with
``(a, b) = spec.ellipse = (5.4, 2.4)`` m between the two centres. Two vehicles' bodies touch
nose to tail at ``|dx| = (length_A + length_B) / 2``, side by side at ``|dy| = (width_A +
width_B) / 2``; the ellipse therefore covers contact for pairs with ``(length_A + length_B) / 2
<= a`` and ``(width_A + width_B) / 2 <= b``. Paired with a reference car of
:data:`REFERENCE_LENGTH_M` x :data:`REFERENCE_WIDTH_M` (the median NGSIM I-80 vehicle, 4.51 x 1.8 m
in the shipped excerpt), a vehicle longer than ``2 a - 4.5 = 6.3`` m or wider than
``2 b - 1.8 = 3.0`` m can be in contact while ``l(s) > 0``: its pairs' values say "no collision
yet" at distances where the bodies already overlap. Such a vehicle is **oversize**; a pair is
oversize when either vehicle is. In the shipped I-80 excerpt that is 5 of its 93 vehicles
(7.2, 10.9, 12.7, 13.5 and 19.7 m: the trucks and buses), none by width.
"""

from __future__ import annotations

import numpy as np
import polars as pl

REFERENCE_LENGTH_M = 4.5  # m: a typical car (median NGSIM I-80 length 4.51 m)
REFERENCE_WIDTH_M = 1.8  # m: its width
DEFAULT_ELLIPSE = (5.4, 2.4)  # m: ConceptSpec().ellipse, the semi-axes of every shipped table's target


def oversize_limits(ellipse=DEFAULT_ELLIPSE) -> tuple[float, float]:
    """``(max length, max width)`` in m of a vehicle whose pairs with the reference car the ellipse covers."""
    a, b = (float(v) for v in ellipse)
    return 2.0 * a - REFERENCE_LENGTH_M, 2.0 * b - REFERENCE_WIDTH_M


def oversize_vehicle(length, width, ellipse=DEFAULT_ELLIPSE) -> np.ndarray:
    """(N,) bool: the vehicle is longer or wider than :func:`oversize_limits` (NaN sizes: False)."""
    max_length, max_width = oversize_limits(ellipse)
    with np.errstate(invalid="ignore"):
        return (np.asarray(length, dtype=np.float64) > max_length) | (np.asarray(width, dtype=np.float64) > max_width)


def oversize_pair(length_a, width_a, length_b, width_b, ellipse=DEFAULT_ELLIPSE) -> np.ndarray:
    """(N,) bool: either vehicle of the pair is oversize."""
    return oversize_vehicle(length_a, width_a, ellipse) | oversize_vehicle(length_b, width_b, ellipse)


def oversize_expr(ellipse=DEFAULT_ELLIPSE) -> pl.Expr:
    """``oversize`` as a polars expression over ``length_a, width_a, length_b, width_b``.

    Null where a size is null and the other sizes do not already make the pair oversize."""
    max_length, max_width = oversize_limits(ellipse)
    big = [(pl.col(f"length_{k}") > max_length) | (pl.col(f"width_{k}") > max_width) for k in ("a", "b")]
    return (big[0] | big[1]).alias("oversize")


__all__ = ["DEFAULT_ELLIPSE", "REFERENCE_LENGTH_M", "REFERENCE_WIDTH_M", "oversize_expr", "oversize_limits",
           "oversize_pair", "oversize_vehicle"]
