"""What a text log without integrity still guarantees under corruption, checked line by line.

A changed digit in a CSV or whitespace file is undetectable (the file stays valid), so a successful
load of a corrupted text log is not compared with the original as a whole. What IS checked, against
an independent parse of the ORIGINAL file's lines (Python's ``csv``/``str.split``, not the readers):

1. every original data line that is still in the file byte for byte ("intact") yields its row in the
   load: the same (vehicle, frame) (traffic-weaving: trial, car, step) with the same values read
   directly from the line (speed, acceleration, length, width, lane; traffic-weaving: speed), so
   damage never spreads to the rows of other lines (x, y, heading and steer are smoothed over
   neighbouring frames and are not compared);
2. every vehicle an intact line names (tidy: also as a leader in ``preceding``) is in the load, or
   listed in ``meta["leaders_not_imported"]`` with a warning line: no vehicle is dropped silently.

Rows of damaged, deleted or truncated lines may change or vanish: that is what a text format cannot
protect (docs/reliability.md, "Not protected").
"""

from __future__ import annotations

import csv
import functools
import math
from collections.abc import Callable

FT = 0.3048

#: One data line's expectation: ((log_id or None for any log, agent, frame), {column: value}).
Row = tuple[tuple, dict[str, float | int]]


def _csv_rows(data: bytes) -> tuple[list[str], list[tuple[bytes, dict[str, str]]]]:
    lines = data.split(b"\n")
    header = next(csv.reader([lines[0].decode("utf-8-sig")]))
    names = [h.strip().strip('"').lower() for h in header]
    out = []
    for raw in lines[1:]:
        if raw.strip():
            fields = next(csv.reader([raw.decode("utf-8")]))
            out.append((raw, dict(zip(names, fields, strict=False))))
    return names, out


def _num(text: str) -> float:
    return float(text.strip().replace(",", ""))


def tidy(data: bytes) -> list[tuple[bytes, Row, set]]:
    _, rows = _csv_rows(data)
    out = []
    for raw, r in rows:
        agent, frame = int(r["vehicle_id"]), int(r["frame_id"])
        values = {"speed": _num(r["v_vel"]), "accel": _num(r["v_acc"]), "length": _num(r["v_length"]),
                  "width": _num(r["v_width"]), "lane": int(r["lane_id"])}
        named = {agent} | ({int(r["preceding"])} if int(r["preceding"]) > 0 else set())
        out.append((raw, ((None, agent, frame), values), named))
    return out


def dtg(data: bytes) -> list[tuple[bytes, Row, set]]:
    _, rows = _csv_rows(data)
    out = []
    for raw, r in rows:
        agent, frame = int(_num(r["vehicle_id"])), int(_num(r["frame_id"]))
        values = {"speed": _num(r["v_vel"]) * FT, "accel": _num(r["v_acc"]) * FT, "length": _num(r["v_length"]) * FT,
                  "width": _num(r["v_width"]) * FT, "lane": int(_num(r["lane_id"]))}
        out.append((raw, ((None, agent, frame), values), {agent}))
    return out


def raw(data: bytes) -> list[tuple[bytes, Row, set]]:
    out = []
    for line in data.split(b"\n"):
        f = line.split()
        if len(f) == 18:
            agent, frame = int(f[0]), int(f[1])
            values = {"speed": float(f[11]) * FT, "accel": float(f[12]) * FT, "length": float(f[8]) * FT,
                      "width": float(f[9]) * FT, "lane": int(f[13])}
            out.append((line, ((None, agent, frame), values), {agent}))
    return out


def tw_csv(data: bytes) -> list[tuple[bytes, Row, set]]:
    _, rows = _csv_rows(data)
    out = []
    for line, r in rows:
        step = int(r["step"])
        for car in (1, 2):
            speed = math.hypot(float(r[f"xd{car}"]), float(r[f"yd{car}"]))
            out.append((line, ((r["trial"], car, step), {"speed": speed}), set()))
    return out


PARSERS: dict[str, Callable[[bytes], list[tuple[bytes, Row, set]]]] = {
    "ngsim-tidy": tidy, "ngsim-dtg": dtg, "ngsim-raw": raw, "ngsim-raw-aligned": raw, "tw-csv": tw_csv}


@functools.lru_cache(maxsize=16)
def _parsed(layout: str, original: bytes) -> tuple:
    return tuple(PARSERS[layout](original))


def check_intact_lines(layout: str, original: bytes, mutated: bytes, log) -> None:
    """Properties 1 and 2 of the module docstring for a successful ``log`` of ``mutated`` (AssertionError)."""
    present = set(mutated.split(b"\n"))
    intact = [entry for entry in _parsed(layout, original) if entry[0] in present]
    frame = log.frame
    columns = sorted({name for _, (_, values), _ in intact for name in values})
    by_key: dict[tuple, list[dict]] = {}
    for r in frame.select("log_id", "agent_id", "frame", *columns).iter_rows(named=True):
        by_key.setdefault((r["agent_id"], r["frame"]), []).append(r)
    for line, ((log_id, agent, frame_no), want), _ in intact:
        rows = [r for r in by_key.get((agent, frame_no), []) if log_id is None or r["log_id"] == log_id]
        assert any(all(_same(r[k], v) for k, v in want.items()) for r in rows), \
            f"intact line {line[:80]!r}: row {(log_id, agent, frame_no)} {want} not in the load (found {rows})"
    agents = set(frame["agent_id"].unique().to_list()) if frame.height else set()
    left_out = set(log.meta.get("leaders_not_imported") or [])
    if left_out:
        assert any("not imported" in w for w in log.warnings), "leaders left out without a warning line"
    named = set().union(*(n for _, _, n in intact)) if intact else set()
    missing = named - agents - left_out
    assert not missing, f"vehicle(s) {sorted(missing)} of intact lines are neither loaded nor named in a warning"


def _same(got, want) -> bool:
    if want is None or got is None:
        return got is want
    if isinstance(want, float):
        return math.isclose(got, want, rel_tol=1e-12, abs_tol=1e-12)
    return got == want
