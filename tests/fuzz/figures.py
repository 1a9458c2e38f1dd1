"""The single-edit figures of docs/reliability.md: what one flipped byte or one changed digit does.

    cd tests && PYTHONPATH=.. python -m fuzz.figures

- ``flips``: 300 single-byte flips (XOR 0xFF at evenly spaced offsets) of the MCAP, frame parquet
  and traffic-weaving NPZ corpora: refused, loaded identical, loaded with a different frame;
- ``digits``: 300 single-digit changes (d -> d + 1 mod 10, evenly spaced over the data lines'
  digits) of the text corpora: refused, identical, changed, and changed loads that carried a
  plausibility warning (what a format without integrity cannot protect).

Prints one JSON object per corpus. Deterministic (no randomness).
"""

from __future__ import annotations

import json
import tempfile
import warnings
from pathlib import Path

import numpy as np

from . import corpus

_PLAUSIBILITY = ("implausible_steps", "dimension_changes", "unknown_lanes")


def _outcome(path: Path, original) -> str:
    from loganalytics import io
    from loganalytics.errors import InputError

    try:
        log = io.import_log(path)
    except InputError:
        return "refused"
    if log.frame.equals(original.frame):
        return "identical"
    warned = any(log.meta.get("warnings", {}).get(k) for k in _PLAUSIBILITY)
    return "changed, warned" if warned else "changed"


def _tally(build, root: Path, edits) -> dict[str, int]:
    from loganalytics import io

    path = build(root)
    original = io.import_log(path)
    data = path.read_bytes()
    counts = {"bytes": len(data)}
    case = root / ("case" + path.suffix)
    for edited in edits(data):
        case.write_bytes(edited)
        kind = _outcome(case, original)
        counts[kind] = counts.get(kind, 0) + 1
    return counts


def flips(data: bytes, n: int = 300):
    for i in np.linspace(0, len(data) - 1, n).astype(int):
        yield data[:i] + bytes([data[i] ^ 0xFF]) + data[i + 1:]


def digits(data: bytes, n: int = 300, skip_header: bool = True):
    start = data.index(b"\n") + 1 if skip_header else 0
    where = [i for i in range(start, len(data)) if 48 <= data[i] <= 57]
    for i in np.array(where)[np.linspace(0, len(where) - 1, n).astype(int)]:
        yield data[:i] + bytes([48 + (data[i] - 47) % 10]) + data[i + 1:]


def main() -> None:
    warnings.simplefilter("ignore")
    root = Path(tempfile.mkdtemp(prefix="fuzz-figures-"))
    for name in ("mcap", "frame", "tw-npz"):
        print(json.dumps({"edit": "byte flip", "corpus": name, **_tally(corpus.BUILDERS[name], root, flips)}))
    for name in ("ngsim-tidy", "ngsim-raw", "ngsim-dtg", "tw-csv"):
        edits = (lambda d: digits(d, skip_header=False)) if name == "ngsim-raw" else digits
        print(json.dumps({"edit": "digit", "corpus": name, **_tally(corpus.BUILDERS[name], root, edits)}))


if __name__ == "__main__":
    main()
