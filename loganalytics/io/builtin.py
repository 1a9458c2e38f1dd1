"""Registers the built-in readers, in detection order (most specific first).

1. ``frame``      a parquet file holding the agent-state frame (a previous import)
2. ``mcap``       an MCAP file with the ``/agents`` topic written by :mod:`.mcap_io`
3. ``ngsim-dtg``  the 25-column data.transportation.gov CSV export (header with ``Location``)
4. ``ngsim-tidy`` the tidy metric I-80 car-following layout (header with ``pair_id``)
5. ``ngsim-raw``  the original 18-column whitespace ``trajectories-*.txt`` (no header, feet)
"""

from __future__ import annotations

from pathlib import Path

from loganalytics.io import Reader, ngsim_dtg, ngsim_raw, ngsim_tidy, register_reader
from loganalytics.io._ngsim import ImportedLog


def _sniff_frame(path: Path, head: bytes) -> bool:
    from loganalytics.io.frame import FRAME_COLUMNS, is_parquet

    if not is_parquet(head):
        return False
    import pyarrow.parquet as pq

    return set(FRAME_COLUMNS) <= set(pq.read_schema(path).names)


def _read_frame(path: Path, **_options) -> ImportedLog:
    from loganalytics.io.frame import frame_summary, read_parquet_frame

    frame, meta, warnings = read_parquet_frame(path)
    meta = {**meta, "imported_from": meta.get("source"), "source": str(path), **frame_summary(frame)}
    meta.pop("format_version", None)
    return ImportedLog(frame=frame, meta=meta, warnings=warnings)


def _sniff_mcap(path: Path, head: bytes) -> bool:
    from loganalytics.io.mcap_io import MCAP_MAGIC

    return head.startswith(MCAP_MAGIC)


def _read_mcap(path: Path, **options) -> ImportedLog:
    from loganalytics.io.mcap_io import read_frame_mcap

    return read_frame_mcap(path, **options)


register_reader(Reader("frame", _sniff_frame, _read_frame, "agent-state frame parquet (a previous import)"))
register_reader(Reader("mcap", _sniff_mcap, _read_mcap, "MCAP, JSON /agents messages (loganalytics.AgentFrame)"))
register_reader(Reader(ngsim_dtg.NAME, ngsim_dtg.sniff, ngsim_dtg.read, "NGSIM data.transportation.gov 25-column CSV"))
register_reader(Reader(ngsim_tidy.NAME, ngsim_tidy.sniff, ngsim_tidy.read, "tidy metric NGSIM car-following CSV"))
register_reader(Reader(ngsim_raw.NAME, ngsim_raw.sniff, ngsim_raw.read,
                       "original NGSIM 18-column whitespace .txt (feet)"))
