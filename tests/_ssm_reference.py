"""Issue 16's surrogate safety measures written out per row: the independent reference of the tests."""

from __future__ import annotations

import math


def ssm_reference(row, length_a: str = "length_a", length_b: str = "length_b"):
    """``(ttc, thw, drac)`` of one pair-state row (a mapping), ``None`` where the measure is undefined."""
    if row["lane_relation"] != "same" or not row["dx"] > 0:
        return None, None, None
    gap = row["dx"] - (row[length_a] + row[length_b]) / 2
    speed = row["v_a"] * math.cos(row["theta_a"])
    closing = speed - row["v_b"] * math.cos(row["theta_b"])
    ttc = gap / closing if closing > 0 and gap > 0 else None
    thw = gap / speed if speed > 0.1 and gap > 0 else None
    drac = closing ** 2 / (2 * gap) if closing > 0 and gap > 0 else 0.0
    return ttc, thw, drac


def with_sizes(rows, agents, length: str = "length", width: str = "width"):
    """``rows`` (pairs) joined with both agents' sizes as ``<length>_a, <width>_a, <length>_b, <width>_b``."""
    sizes = agents.select("log_id", "frame", "agent_id", "length", "width")
    for side, key in (("a", "ego_id"), ("b", "other_id")):
        rows = rows.join(sizes.rename({"agent_id": key, "length": f"{length}_{side}", "width": f"{width}_{side}"}),
                         on=["log_id", "frame", key], how="left")
    return rows
