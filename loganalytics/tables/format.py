"""On-disk format of value tables: one compressed ``.npz`` per table, no pickle.

A table file holds exactly two arrays:

- ``values``: float32, shape ``(n_dx, n_dy, n_theta_a, n_v_a, n_theta_b, n_v_b)``;
- ``header``: uint8, the UTF-8 bytes of one JSON object::

    {"format": "loganalytics.value_table", "format_version": 2,
     "concept": "wc-hj", "axes": [{"name": "dx", "unit": "m", "lo": -20.0, "hi": 20.0, "n": 41}, ...],
     "spec": {...}, "params": {...} | null, "metadata": {...},
     "values": {"dtype": "float32", "shape": [...]}, "checksum": "sha256:..."}

The axis names say which chart the values are stored in: the last axis ``v_b`` (physical) or
``dv = v_b - v_a`` (relative, format version 2). Version-1 files (always physical) still load.
The checksum (:attr:`ValueTable.checksum`) covers the values' bytes and the canonical JSON of
``concept, axes, spec, params, metadata``. :func:`load` refuses, with one
:class:`~loganalytics.errors.InputError` line naming the file, anything it cannot vouch for:
a missing, truncated or non-npz file, a foreign or newer format, wrong dtype or shape, or a
checksum that does not match.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from loganalytics.atomic import atomic_path
from loganalytics.errors import InputError, check_format_version
from loganalytics.npz import CONTAINER_ERRORS, open_npz
from loganalytics.tables.table import CHARTS, NDIM, ValueTable

FORMAT_NAME = "loganalytics.value_table"
FORMAT_VERSION = 2  # 2: the relative-speed chart (last axis dv); version-1 files are physical
SUFFIX = ".npz"
MANIFEST = "manifest.json"  # beside the shipped tables: what each one is (loganalytics.reach.manifest)
ENV_VAR = "LOGANALYTICS_TABLES"
MAX_TABLE_BYTES = 512 << 20  # expanded size of one member: 128M float32 nodes, 25x the largest shipped grid
MAX_NODES = MAX_TABLE_BYTES // 4  # grid nodes a header may declare


def default_dir() -> Path:
    """The shipped value tables: ``$LOGANALYTICS_TABLES`` if set, else the package's (:mod:`loganalytics.resources`)."""
    from loganalytics import resources

    return resources.path("tables")


def _header_bytes(table: ValueTable) -> bytes:
    header = {
        "format": FORMAT_NAME,
        "format_version": FORMAT_VERSION,
        **table.header(),
        "values": {"dtype": "float32", "shape": list(table.shape)},
        "checksum": table.checksum,
    }
    return json.dumps(header, sort_keys=True, indent=1, allow_nan=False).encode("utf-8")


def save(table: ValueTable, path: str | os.PathLike) -> Path:
    """Write ``table`` atomically; ``path`` is a ``*.npz`` file or a directory (-> ``<dir>/<concept>.npz``)."""
    path = Path(path)
    if path.suffix != SUFFIX and path.exists() and not path.is_dir():
        raise InputError(path, f"exists and is not a directory; name a *{SUFFIX} file or a directory for the table")
    target = path if path.suffix == SUFFIX else path / f"{table.concept}{SUFFIX}"
    header = np.frombuffer(_header_bytes(table), dtype=np.uint8)
    with atomic_path(target) as tmp, open(tmp, "wb") as fh:
        np.savez_compressed(fh, values=table.values.astype("<f4", copy=False), header=header)
    return target


def table_files(directory: Path) -> list[Path]:
    """The table files of a directory: ``*.npz``, not hidden (atomic temp files are hidden), sorted."""
    return sorted(p for p in directory.glob(f"*{SUFFIX}") if p.is_file() and not p.name.startswith("."))


def load(path: str | os.PathLike) -> ValueTable:
    """Load one table from a ``.npz`` file, or from a directory that holds exactly one."""
    path = Path(path)
    if path.is_dir():
        files = table_files(path)
        if not files:
            raise InputError(path, f"no value table (*{SUFFIX}) in this directory")
        if len(files) > 1:
            names = ", ".join(p.name for p in files)
            raise InputError(path, f"holds {len(files)} value tables ({names}); name one file, or use load_dir")
        path = files[0]
    return _load_file(path)


def load_dir(path: str | os.PathLike, *, check_manifest: bool = True) -> dict[str, ValueTable]:
    """Every table in a directory (not recursive), keyed by concept; an empty directory is an error.

    The shipped directory's tables must match its ``manifest.json`` (:func:`check_manifest_of`)."""
    path = Path(path)
    if not path.is_dir():
        raise InputError(path, "no such directory" if not path.exists() else "not a directory of value tables")
    files = table_files(path)
    if not files:
        raise InputError(path, f"no value table (*{SUFFIX}) in this directory")
    out: dict[str, ValueTable] = {}
    origin: dict[str, Path] = {}
    for file in files:
        table = _load_file(file)
        if table.concept in out:
            raise InputError(file, f"concept {table.concept!r} is also in {origin[table.concept].name}; keep one")
        out[table.concept] = table
        origin[table.concept] = file
    if check_manifest and path.resolve() == default_dir().resolve():
        check_manifest_of(path, out, origin)
    return out


def check_manifest_of(directory: Path, loaded: dict[str, ValueTable], files: dict[str, Path]) -> None:
    """Refuse tables of ``directory`` that its ``manifest.json`` does not list with the same checksum.

    Applied to the shipped tables (:func:`default_dir`): a table replaced or edited there without
    ``python -m loganalytics.reach.manifest DIR`` (``tables build`` runs it) is not what was verified.
    """
    from loganalytics import jsonfile

    manifest_path = directory / MANIFEST
    if not manifest_path.exists():
        return
    manifest = jsonfile.load(manifest_path, "not a valid table manifest")
    entries = manifest.get("tables") if isinstance(manifest, dict) else None
    if not isinstance(entries, dict):
        raise InputError(manifest_path, "not a valid table manifest: no 'tables' object")
    for concept, table in loaded.items():
        listed = entries.get(concept)
        listed = listed.get("checksum") if isinstance(listed, dict) else None
        if listed != table.checksum:
            what = "is not listed in" if listed is None else "has another checksum than"
            raise InputError(files[concept], f"{what} {MANIFEST} (the shipped tables were changed); rebuild with "
                                             f"value_tables/build.sh or rerun python -m loganalytics.reach.manifest")


def read_header(path: str | os.PathLike) -> dict[str, Any]:
    """The JSON header of a table file, validated for format and version (values not read)."""
    path = Path(path)
    with _open_npz(path) as npz:
        return _parse_header(path, npz)


def _open_npz(path: Path):
    if not path.exists():
        raise InputError(path, "no such file")
    if path.is_dir():
        raise InputError(path, "is a directory, expected a value table file")
    return open_npz(path, MAX_TABLE_BYTES, "not a value table")


def _reason(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def _parse_header(path: Path, npz) -> dict[str, Any]:
    names = set(npz.files)
    if "header" not in names or "values" not in names:
        raise InputError(path, f"not a value table: the .npz lacks 'header'/'values' (has {sorted(names)})")
    try:
        raw = npz["header"]
        if raw.dtype != np.uint8 or raw.ndim != 1:
            raise ValueError(f"header array has dtype {raw.dtype} and {raw.ndim} dims, expected 1-D uint8")
        header = json.loads(raw.tobytes().decode("utf-8"))
    except (*CONTAINER_ERRORS, UnicodeDecodeError) as exc:
        raise InputError(path, f"not a value table: unreadable header ({_reason(exc)})") from None
    if not isinstance(header, dict) or header.get("format") != FORMAT_NAME:
        got = header.get("format") if isinstance(header, dict) else None
        raise InputError(path, f"not a value table: format is {got!r}, expected {FORMAT_NAME!r}")
    check_format_version(path, header.get("format_version"), FORMAT_VERSION, "value-table",
                         "upgrade loganalytics or rebuild the table")
    return header


def _axes_from_header(path: Path, header: dict[str, Any]) -> tuple[tuple[np.ndarray, ...], str]:
    """``(axes, chart)``: the chart is named by the last axis (``v_b`` physical, ``dv`` relative)."""
    records = header.get("axes")
    names = CHARTS["physical"]
    if not isinstance(records, list) or len(records) != NDIM:
        raise InputError(path, f"header 'axes' must list {NDIM} axes {names}")
    last = records[-1].get("name") if isinstance(records[-1], dict) else None
    chart = "relative" if last == "dv" and header.get("format_version", 1) >= 2 else "physical"
    names = CHARTS[chart]
    bounds = []
    for d, rec in enumerate(records):
        try:
            if rec["name"] != names[d]:
                raise ValueError(f"axis {d} is {rec['name']!r}, expected {names[d]!r}")
            lo, hi, n = float(rec["lo"]), float(rec["hi"]), rec["n"]
            if not isinstance(n, int) or isinstance(n, bool) or n < 2 or not lo < hi:
                raise ValueError(f"axis {names[d]!r} needs lo < hi and an integer n >= 2, got {rec}")
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(path, f"bad axis record in header: {exc}") from None
        bounds.append((lo, hi, n))
    shape = tuple(n for _, _, n in bounds)
    if math.prod(shape) > MAX_NODES:  # checked before the axes (or the values) are allocated
        raise InputError(path, f"header declares {math.prod(shape):,} nodes {shape}; at most {MAX_NODES:,} are read")
    return tuple(np.linspace(lo, hi, n) for lo, hi, n in bounds), chart


def _stored_array_header(path: Path, npz, name: str) -> tuple[tuple[int, ...], np.dtype]:
    """``(shape, dtype)`` that member ``name`` declares in its ``.npy`` header, read without the data."""
    try:
        with npz.zip.open(f"{name}.npy") as member:
            version = np.lib.format.read_magic(member)
            read = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
            shape, _, dtype = read(member)
    except (KeyError, *CONTAINER_ERRORS) as exc:
        raise InputError(path, f"value table is truncated or corrupt ({_reason(exc)})") from None
    return tuple(shape), dtype


def _load_file(path: Path) -> ValueTable:
    with _open_npz(path) as npz:
        header = _parse_header(path, npz)
        axes, chart = _axes_from_header(path, header)
        shape = tuple(a.size for a in axes)
        stored_shape, stored_dtype = _stored_array_header(path, npz, "values")
        if stored_dtype != np.float32:  # both from the member's own header, before the values are allocated
            raise InputError(path, f"values have dtype {stored_dtype}, expected float32")
        if stored_shape != shape:
            raise InputError(path, f"values have shape {stored_shape}, the header's axes need {shape}")
        try:
            values = npz["values"]
        except CONTAINER_ERRORS as exc:
            raise InputError(path, f"value table is truncated or corrupt ({_reason(exc)})") from None
    try:
        table = ValueTable(
            concept=header.get("concept"),
            axes=axes,
            values=values,
            spec=header.get("spec"),
            params=header.get("params"),
            metadata=header.get("metadata") or {},
            chart=chart,
        )
    except ValueError as exc:
        raise InputError(path, f"invalid value table: {exc}") from None
    stored = header.get("checksum")
    if stored != table.checksum:
        raise InputError(path, f"checksum mismatch (header says {str(stored)[:23]}..., content gives "
                               f"{table.checksum[:23]}...): the table is corrupt or was edited")
    return table
