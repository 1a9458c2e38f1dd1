"""Per-site lane meanings of the four NGSIM study sites, and which lanes are adjacent.

Sources (copies in shared/data/ngsim/): the FHWA "Vehicle Trajectory File Data Dictionary"
(I-80 edition) and the I-80 metadata document, column N (Lane_ID); the dataset README for
US-101. Lane 1 is always the leftmost lane in the direction of travel, numbers grow to the
right (Local_X grows to the right too).

- I-80 (Emeryville, CA): 1-6 main lanes left to right, 7 = on-ramp at Powell Street (joins on the
  right of lane 6), 9 = right shoulder.
- US-101 (Los Angeles, CA): 1-5 main lanes left to right, 6 = auxiliary lane (Ventura on-ramp to
  Cahuenga off-ramp, right of lane 5), 7 = Ventura Blvd on-ramp, 8 = Cahuenga Blvd off-ramp
  (both join the auxiliary lane).
- Lankershim Blvd (Los Angeles) and Peachtree St (Atlanta), arterials: their lane dictionaries are
  not among the documents held here. Lanes are kept as numbered in the file; only ids 1-9 are
  treated as through lanes numbered from the left, so adjacency is |difference| = 1 among them,
  and other ids (turn bays, e.g. 11 in the Peachtree excerpt) are "other" to every lane.

A log whose site is unknown (a raw .txt file says nothing about its site) uses the generic rule:
two lanes are adjacent when their ids differ by one.
"""

from __future__ import annotations

from collections.abc import Mapping

SITES = ("us-101", "i-80", "lankershim", "peachtree")

_MEANINGS: dict[str, dict[int, str]] = {
    "i-80": {**{i: f"main lane {i} (1 = leftmost)" for i in range(1, 7)}, 7: "on-ramp at Powell Street",
             9: "right shoulder"},
    "us-101": {
        **{i: f"main lane {i} (1 = leftmost)" for i in range(1, 6)},
        6: "auxiliary lane (Ventura on-ramp to Cahuenga off-ramp)",
        7: "Ventura Boulevard on-ramp",
        8: "Cahuenga Boulevard off-ramp",
    },
}

# unordered adjacent lane pairs (left neighbour, right neighbour)
_ADJACENT: dict[str, frozenset[tuple[int, int]]] = {
    "i-80": frozenset({(1, 2), (2, 3), (3, 4), (4, 5), (5, 6), (6, 7), (7, 9)}),
    "us-101": frozenset({(1, 2), (2, 3), (3, 4), (4, 5), (5, 6), (6, 7), (6, 8)}),
    "lankershim": frozenset((i, i + 1) for i in range(1, 9)),
    "peachtree": frozenset((i, i + 1) for i in range(1, 9)),
}


def canonical_site(name: str | None) -> str | None:
    """``"I-80"``, ``"i80"``, ``"US 101"`` ... -> one of :data:`SITES`; None stays None."""
    if name is None:
        return None
    key = "".join(ch for ch in str(name).lower() if ch.isalnum())
    table = {"us101": "us-101", "101": "us-101", "i80": "i-80", "80": "i-80", "lankershim": "lankershim",
             "peachtree": "peachtree"}
    if key not in table:
        raise ValueError(f"unknown NGSIM site {name!r} (known: {', '.join(SITES)})")
    return table[key]


def lane_meanings(site: str | None) -> dict[str, str]:
    """Lane id (as a string, for JSON) -> meaning; a short note where the site is not documented here."""
    site = canonical_site(site)
    if site in _MEANINGS:
        return {str(k): v for k, v in _MEANINGS[site].items()}
    if site is None:
        return {"note": "site unknown: lane ids as in the file, 1 = leftmost by NGSIM convention"}
    return {"note": f"{site}: lane ids as in the file (1 = leftmost); the arterial lane dictionary is not held here, "
                    "ids >= 10 treated as special lanes"}


def lane_ids(site: str | None) -> frozenset[int] | None:
    """The lane ids a documented site layout has (I-80, US-101), or None where the layout is not held
    here (the arterials, an unknown or non-NGSIM site): then any id is possible."""
    try:
        site = canonical_site(site)
    except ValueError:
        return None
    return frozenset(_MEANINGS[site]) if site in _MEANINGS else None


def adjacent_pairs(site: str | None, lanes: range = range(1, 10)) -> frozenset[tuple[int, int]]:
    """Ordered (lane_a, lane_b) pairs that are adjacent at ``site`` (both orders included).
    Unknown site: ids differing by one, for every id in ``lanes``."""
    site = canonical_site(site)
    base = _ADJACENT.get(site) if site else frozenset((i, i + 1) for i in lanes)
    return frozenset(base | {(b, a) for a, b in base})


def adjacency_table(sites: Mapping[str, str | None] | str | None, log_ids) -> dict[str, list]:
    """Columns (log_id, ego_lane, other_lane) of the adjacent lane pairs, for a polars join.

    ``sites``: one site name for every log, a mapping log_id -> site, or None (generic rule,
    which for lane ids up to 99 is |difference| = 1)."""
    out: dict[str, list] = {"log_id": [], "ego_lane": [], "other_lane": []}
    for log_id in log_ids:
        site = sites.get(log_id) if isinstance(sites, Mapping) else sites
        pairs = adjacent_pairs(site) if site else adjacent_pairs(None, range(100))
        for a, b in sorted(pairs):
            out["log_id"].append(log_id)
            out["ego_lane"].append(a)
            out["other_lane"].append(b)
    return out
