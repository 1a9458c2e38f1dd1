"""The scored file's layout: column names, the row key, the format name and metadata key.

Per concept ``c`` (column suffix ``c`` with ``-`` spelled ``_``, e.g. ``wc_hj``) a scored frame
has ``value_<c>``, ``unsafe_<c>`` and ``inside_<c>``; rows are sorted by :data:`KEY_COLUMNS`.
"""

from __future__ import annotations

from collections.abc import Iterable

SCORED_FORMAT = "loganalytics.scored"
SCORED_FORMAT_VERSION = 2  # 2: row digests under DIGEST_KEY (score/writer.py, score/reader.py)
METADATA_KEY = b"loganalytics"
DIGEST_KEY = b"loganalytics.digest"

STATE_COLUMNS = ("dx", "dy", "theta_a", "v_a", "theta_b", "v_b")
KEY_COLUMNS = ("log_id", "frame", "ego_id", "other_id")
#: Per pair state measures beside the concepts (docs/score.md), with their units (None: a flag).
MEASURE_UNITS = {"ttc": "s", "thw": "s", "drac": "m/s^2", "oversize": None}
MEASURE_COLUMNS = tuple(MEASURE_UNITS)
#: The ego's observed controls at each pair state, from the log (the contender's: its own row as ego).
CONTROL_UNITS = {"accel_a": "m/s^2", "steer_a": "tan(delta)"}


def suffix(concept: str) -> str:
    """Column suffix of a concept: ``"wc-hj" -> "wc_hj"``."""
    return concept.replace("-", "_")


def value_column(concept: str) -> str:
    return f"value_{suffix(concept)}"


def unsafe_column(concept: str) -> str:
    return f"unsafe_{suffix(concept)}"


def inside_column(concept: str) -> str:
    return f"inside_{suffix(concept)}"


def scored_suffixes(columns: Iterable[str]) -> list[str]:
    """Concept suffixes present in a scored frame's columns, in column order."""
    return [c[len("value_"):] for c in columns if c.startswith("value_")]
