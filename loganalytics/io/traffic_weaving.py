"""Traffic-weaving trials (Schmerling et al., ICRA 2018) -> the normalized agent-state frame.

Three layouts of the same recordings are read (see examples/data/traffic_weaving/README.md):

- ``.jld``: Julia JLD, i.e. HDF5 behind a 512-byte user block; datasets ``car1`` and
  ``car2`` of h5py shape (6, T, 1), state order ``x, y, xd, yd, xdd, ydd``. One trial per
  file (log_id = file stem). A directory is read as all of its ``*.jld`` files.
- ``.npz``: ``car1``, ``car2`` (n, T_max, 6) zero-padded after ``traj_lengths``,
  ``trial_names`` (n,), optional ``dt``; loaded with ``allow_pickle=False``.
- ``.csv``: one row per trial and step, columns ``trial, step, t, x1..ydd1, x2..ydd2``.

Frames. The simulator (VIRES VTD) frame has x along the road, in the direction of travel
(every recorded ``xd`` is positive), and y lateral; VTD's inertial frame is right-handed
with z up, so y points to the left of travel, as in docs/design.md §2. No axis is flipped.
The upper lane (y > -4, centre -1.834 m) is therefore the LEFT lane: ``lane`` is 1 for the
left lane, 2 for the right lane (y <= -4, centre -6.094 m), null outside the road
y in [-8, -1] (counted in the metadata). Recorded positions are VTD's reference point
(rear axle); the frame's ``x, y`` are the bounding-box centre, ``REF_TO_CENTRE`` = 1.3655 m
ahead along the heading (option ``centre_offset``).

Controls (closed form from the simulator's velocities and accelerations, no smoothing):
``heading = atan2(yd, xd)``, ``speed = hypot(xd, yd)``, ``accel = (xd xdd + yd ydd) / v``,
``yaw_rate = (xd ydd - yd xdd) / v^2`` and ``steer = tan(delta) = yaw_rate L / v``
(L = the concept spec's wheelbase). Rows slower than ``MIN_SPEED`` get their heading,
accel and steer from :func:`_fill_low_speed` (heading held, steer 0), counted in the metadata.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from loganalytics.digest import content_sha256
from loganalytics.errors import InputError
from loganalytics.inputs import check_input_file, check_text_lines
from loganalytics.npz import CONTAINER_ERRORS, open_npz

STATE_NAMES = ("x", "y", "xd", "yd", "xdd", "ydd")
CSV_COLUMNS = ("trial", "step", "t") + tuple(f"{n}{car}" for car in (1, 2) for n in STATE_NAMES)
DT = 0.1  # s, the 10 Hz grid the upstream extraction interpolates onto
LANE_DIVIDER_Y = -4.0  # m
ROAD_Y = (-8.0, -1.0)  # m, outer lane boundaries
LANE_CENTRES = {1: -1.83363, 2: -6.09404}  # m: lane 1 = upper = left of travel, lane 2 = lower = right
CAR_LENGTH = 4.221  # m (VTD car size)
CAR_WIDTH = 1.762  # m
REF_TO_CENTRE = 1.3655  # m, VTD offX: rear-axle reference point -> bounding-box centre
MIN_SPEED = 0.5  # m/s; below it heading/accel/steer are undefined
AGENT_IDS = (1, 2)  # car1 = robot (planner or scripted), car2 = human driver
FORMAT_NAMES = {"jld": "traffic-weaving-jld", "npz": "traffic-weaving-npz", "csv": "traffic-weaving-csv"}

_JLD_MAGIC = b"Julia data file"
# HDF5's own filters (H5Zpublic.h): deflate, shuffle, fletcher32, szip, nbit, scaleoffset
_BUILTIN_FILTERS = frozenset(range(1, 7))
_HDF5_MAGIC = b"\x89HDF\r\n\x1a\n"


@dataclass(frozen=True)
class Trial:
    """One recorded trial: ``car1``, ``car2`` float64 arrays (T, 6) of ``STATE_NAMES``."""

    name: str
    car1: np.ndarray
    car2: np.ndarray
    source: Path
    dt: float = DT


# --------------------------------------------------------------------------- control inference


def infer_controls(xd, yd, xdd, ydd, wheelbase: float, min_speed: float = MIN_SPEED) -> dict[str, np.ndarray]:
    """Closed-form simple-car state and controls from planar velocity and acceleration.

    All inputs are arrays of one shape (m/s, m/s^2). Returns ``heading`` (rad), ``speed``
    (m/s), ``accel`` (m/s^2, along the velocity), ``yaw_rate`` (rad/s) and ``steer``
    (tan delta = yaw_rate L / v). Where ``speed < min_speed`` heading, accel, yaw rate and
    steer are NaN (the direction of travel is undefined).
    """
    xd, yd, xdd, ydd = (np.asarray(a, np.float64) for a in (xd, yd, xdd, ydd))
    speed = np.hypot(xd, yd)
    moving = speed >= min_speed
    v = np.where(moving, speed, np.nan)
    heading = np.where(moving, np.arctan2(yd, xd), np.nan)
    accel = (xd * xdd + yd * ydd) / v
    yaw_rate = (xd * ydd - yd * xdd) / v**2
    steer = yaw_rate * wheelbase / v
    return {"heading": heading, "speed": speed, "accel": accel, "yaw_rate": yaw_rate, "steer": steer}


def _fill_low_speed(ctl: dict[str, np.ndarray], xdd, ydd) -> dict[str, np.ndarray]:
    """Fill the rows where :func:`infer_controls` is undefined (speed < MIN_SPEED): heading from
    the nearest earlier moving row (else the nearest later one, else 0), accel = the planar
    acceleration along that heading, yaw rate and steer 0. Adds the count as ``low_speed``."""
    heading = ctl["heading"]
    bad = ~np.isfinite(heading)
    out = dict(ctl, low_speed=int(bad.sum()))
    if not bad.any():
        return out
    idx = np.arange(len(heading))
    good = np.where(~bad, idx, -1)
    prev = np.maximum.accumulate(good)
    nxt = np.where(~bad, idx, len(idx))[::-1]
    nxt = np.minimum.accumulate(nxt)[::-1]
    src = np.where(prev >= 0, prev, nxt)
    filled = np.where(src < len(idx), heading[np.clip(src, 0, len(idx) - 1)], 0.0)
    heading = np.where(bad, filled, heading)
    accel = np.where(bad, np.cos(heading) * xdd + np.sin(heading) * ydd, ctl["accel"])
    out.update(heading=heading, accel=accel, yaw_rate=np.where(bad, 0.0, ctl["yaw_rate"]),
               steer=np.where(bad, 0.0, ctl["steer"]))
    return out


def lane_of(y) -> np.ndarray:
    """Lane number from lateral position (m): 1 left/upper (y > -4), 2 right/lower; 0 off the road."""
    y = np.asarray(y, np.float64)
    on_road = (y >= ROAD_Y[0]) & (y <= ROAD_Y[1])
    return np.where(on_road, np.where(y > LANE_DIVIDER_Y, 1, 2), 0).astype(np.int64)


# --------------------------------------------------------------------------- layouts


def _check_states(path: Path, name: str, car: str, states: np.ndarray, where: str = "") -> np.ndarray:
    states = np.asarray(states, np.float64)
    if states.ndim != 2 or states.shape[1] != len(STATE_NAMES):
        raise InputError(path, f"trial {name!r}: {car} must have {len(STATE_NAMES)} states per step, "
                               f"got shape {states.shape}")
    if states.shape[0] == 0:
        raise InputError(path, f"trial {name!r}: {car} has no steps")
    bad = ~np.isfinite(states)
    if bad.any():
        step, col = np.argwhere(bad)[0]
        raise InputError(path, f"trial {name!r}: {car} {STATE_NAMES[col]} is not finite at step {step}{where}")
    return states


#: Steps a JLD dataset may declare (10 Hz: 27.8 h; (6, T, 1) float64 is then 48 MB per car). The
#: recorded trials have 50-53 steps; the declared shape is checked before anything is read.
MAX_JLD_STEPS = 1_000_000


def _jld_states(path: Path, h5, car: str) -> np.ndarray:
    """The (6, T, 1) dataset ``car`` as stored in this file, checked before it is read: a hard link
    to a plain dataset (not an external or soft link, a group or a named type), not virtual, no
    external raw storage, only HDF5's built-in filters, a numeric type, a shape within limits."""
    import h5py

    link = h5.get(car, getlink=True)  # the link itself: nothing is resolved or opened
    if link is None:
        raise InputError(path, f"not a traffic-weaving trial: no {car!r} dataset (found {sorted(map(str, h5.keys()))})")
    if not isinstance(link, h5py.HardLink):
        target = getattr(link, "path", "")
        target = f"{getattr(link, 'filename', '')}:{target}" if isinstance(link, h5py.ExternalLink) else target
        raise InputError(path, f"{car!r} is an HDF5 {type(link).__name__} (to {target!r}); only datasets stored in "
                               "this file are read")
    ds = h5.get(car)
    if not isinstance(ds, h5py.Dataset):
        raise InputError(path, f"{car!r} is an HDF5 {type(ds).__name__}, expected a dataset")
    plist = ds.id.get_create_plist()
    layout = plist.get_layout()
    if layout == h5py.h5d.VIRTUAL:
        raise InputError(path, f"dataset {car!r} is a virtual dataset (its data lives in other files); refused")
    if plist.get_external_count():
        external = [plist.get_external(i)[0].decode(errors="replace") for i in range(plist.get_external_count())]
        raise InputError(path, f"dataset {car!r} keeps its data in external file(s) {external}; refused")
    if layout not in (h5py.h5d.COMPACT, h5py.h5d.CONTIGUOUS, h5py.h5d.CHUNKED):
        raise InputError(path, f"dataset {car!r} has an unknown storage layout {layout}")
    filters = [plist.get_filter(i)[0] for i in range(plist.get_nfilters())]
    unknown = [f for f in filters if f not in _BUILTIN_FILTERS]
    if unknown:  # HDF5 would look for a plugin library to decode these
        raise InputError(path, f"dataset {car!r} uses HDF5 filter(s) {unknown} that are not built in; refused")
    shape, dtype = ds.shape, ds.dtype
    if len(shape) != 3 or shape[0] != len(STATE_NAMES) or shape[2] != 1 or not 1 <= shape[1] <= MAX_JLD_STEPS:
        raise InputError(path, f"dataset {car!r} has shape {shape}, expected (6, T, 1) of x, y, xd, yd, xdd, ydd "
                               f"with 1 <= T <= {MAX_JLD_STEPS:,}")
    if dtype.kind not in "fiu" or dtype.itemsize > 8:
        raise InputError(path, f"dataset {car!r} is not a plain numeric array ({dtype})")
    return ds[()]


def read_jld(path: str | Path) -> list[Trial]:
    """One trial from a JLD/HDF5 file (log_id = file stem); only data stored in the file itself."""
    import h5py

    path = check_input_file(path)
    try:
        with h5py.File(path, "r") as h5:
            cars = {car: _check_states(path, path.stem, car, _jld_states(path, h5, car)[:, :, 0].T)
                    for car in ("car1", "car2")}
    except (OSError, RuntimeError, KeyError, ValueError,
            TypeError) as exc:  # h5py's reactions to a corrupt HDF5 structure
        raise InputError(path, f"cannot read as HDF5/JLD: {' '.join(str(exc).split())}") from None
    if len(cars["car1"]) != len(cars["car2"]):
        raise InputError(path, f"car1 has {len(cars['car1'])} steps but car2 has {len(cars['car2'])}")
    return [Trial(path.stem, cars["car1"], cars["car2"], path)]


def read_jld_dir(path: str | Path) -> list[Trial]:
    """Every ``*.jld`` trial in a directory (sorted by name); each must be a regular file."""
    path = check_input_file(path, directory=True)
    files = sorted(path.glob("*.jld"))
    if not files:
        raise InputError(path, "directory holds no .jld traffic-weaving trials")
    return [trial for f in files for trial in read_jld(f)]


# A zip member numpy may expand: the padded arrays of all 72 recorded trials are ~10 MB in all.
MAX_NPZ_MEMBER_BYTES = 1 << 30


def read_npz(path: str | Path) -> list[Trial]:
    """Trials from the padded NPZ layout (car1, car2, traj_lengths, trial_names[, dt])."""
    path = check_input_file(path)
    try:
        with open_npz(path, MAX_NPZ_MEMBER_BYTES, "not a traffic-weaving NPZ") as data:
            missing = sorted({"car1", "car2", "traj_lengths", "trial_names"} - set(data.files))
            if missing:
                raise InputError(path,
                                 f"not a traffic-weaving NPZ: missing array(s) {missing} (found {sorted(data.files)})")
            car1, car2 = data["car1"], data["car2"]
            lengths, names = data["traj_lengths"], data["trial_names"]
            dt = round(float(data["dt"]), 6) if "dt" in data.files else DT  # stored as float32
    except InputError:
        raise
    except ValueError as exc:  # object arrays need pickle: refused
        raise InputError(path, f"unreadable NPZ ({' '.join(str(exc).split())})") from None
    except (KeyError, *CONTAINER_ERRORS) as exc:  # corrupt zip (ValueError, pickle's, is caught above)
        raise InputError(path, f"not a readable NPZ archive ({exc.__class__.__name__}: "
                               f"{' '.join(str(exc).split())})") from None
    n = len(names)
    for key, arr in (("car1", car1), ("car2", car2)):
        if arr.ndim != 3 or arr.shape[0] != n or arr.shape[2] != len(STATE_NAMES):
            raise InputError(path, f"array {key!r} has shape {arr.shape}, expected ({n}, T_max, 6) for {n} trial names")
    if car1.shape != car2.shape or lengths.shape != (n,):
        raise InputError(path, f"shapes disagree: car1 {car1.shape}, car2 {car2.shape}, traj_lengths {lengths.shape}")
    if not (math.isfinite(dt) and dt > 0):
        raise InputError(path, f"dt must be a positive number, got {dt}")
    trials = []
    for i, (name, length) in enumerate(zip(names.tolist(), lengths.tolist(), strict=True)):
        if not 0 < length <= car1.shape[1]:
            raise InputError(path, f"trial {name!r}: traj_lengths {length} outside 1..{car1.shape[1]}")
        trials.append(Trial(
            str(name),
            _check_states(path, name, "car1", car1[i, :length]),
            _check_states(path, name, "car2", car2[i, :length]),
            path,
            dt,
        ))
    return trials


def read_csv(path: str | Path) -> list[Trial]:
    """Trials from the long CSV layout (one row per trial and step)."""
    import polars as pl

    path = check_input_file(path)
    check_text_lines(path)
    try:
        raw = pl.read_csv(path, infer_schema_length=0)  # all strings: typed below, so errors name the line
    except (pl.exceptions.ComputeError, pl.exceptions.NoDataError, OSError) as exc:
        raise InputError(path, f"not a readable CSV ({' '.join(str(exc).split())[:200]})") from None
    missing = [c for c in CSV_COLUMNS if c not in raw.columns]
    if missing:
        raise InputError(path, f"not a traffic-weaving CSV: missing column(s) {missing}", line=1)
    if raw.height == 0:
        raise InputError(path, "no data rows")
    numeric = [c for c in CSV_COLUMNS if c != "trial"]
    typed = raw.select(
        pl.col("trial"),
        *[pl.col(c).str.strip_chars().cast(pl.Int64 if c == "step" else pl.Float64, strict=False) for c in numeric],
    ).with_row_index("line", offset=2)
    for c in ("trial",) + tuple(numeric):
        not_finite = ~pl.col(c).is_finite() if c not in ("trial", "step") else pl.lit(False)
        bad = typed.filter(pl.col(c).is_null() | not_finite)
        if bad.height:
            line = int(bad["line"][0])
            value = raw[line - 2, c]
            col = raw.columns.index(c) + 1
            raise InputError(path,
                             f"column {c!r}: {value!r} is not a finite number" if c != "trial" else "empty trial name",
                             line=line, column=col)
    trials = []
    for (name,), group in typed.group_by("trial", maintain_order=True):
        steps = group["step"].to_numpy()
        if not np.array_equal(steps, np.arange(len(steps))):
            k = int(np.argmax(steps != np.arange(len(steps))))
            raise InputError(path,
                             f"trial {name!r}: steps must run 0, 1, 2, ... in order, got {steps[k]} at position {k}",
                             line=int(group["line"][k]))
        t = group["t"].to_numpy()
        dt = float(np.median(np.diff(t))) if len(t) > 1 else DT
        if len(t) > 1 and not np.allclose(np.diff(t), dt, atol=1e-3):
            raise InputError(path, f"trial {name!r}: time steps are not uniform "
                                   f"(dt from {np.diff(t).min():.4f} to {np.diff(t).max():.4f} s)")
        cars = [group.select([f"{n}{car}" for n in STATE_NAMES]).to_numpy() for car in (1, 2)]
        trials.append(Trial(str(name), cars[0], cars[1], path, dt if len(t) > 1 else DT))
    names = [t.name for t in trials]
    if len(set(names)) != len(names):
        raise InputError(path, "a trial's rows are not contiguous (trial names repeat after other trials)")
    return trials


# --------------------------------------------------------------------------- detection


def sniff(path: str | Path, head: bytes) -> str | None:
    """Which layout ``path`` holds (``"jld" | "npz" | "csv" | "jld-dir"``), or None."""
    path = Path(path)
    if path.is_dir():
        return "jld-dir" if any(path.glob("*.jld")) else None
    if head.startswith(_JLD_MAGIC) or (path.suffix.lower() == ".jld" and head[:8] == _HDF5_MAGIC):
        return "jld"
    if head.startswith(b"PK\x03\x04") and b"car1.npy" in head[:200]:
        return "npz"
    first = head.split(b"\n", 1)[0].strip().decode("utf-8", "replace")
    if [c.strip() for c in first.split(",")][: len(CSV_COLUMNS)] == list(CSV_COLUMNS):
        return "csv"
    return None


def _head(path: Path, n: int = 1024) -> bytes:
    if path.is_dir():
        return b""
    with open(path, "rb") as fh:
        return fh.read(n)


def read_trials(path: str | Path, layout: str = "auto") -> tuple[list[Trial], str]:
    """All trials in ``path`` and the layout that was read."""
    path = check_input_file(path, directory=True)
    if layout == "auto":
        try:
            layout = sniff(path, _head(path))
        except OSError as exc:
            raise InputError(path, f"cannot read: {exc.strerror or exc}") from None
        if layout is None and path.is_dir():
            raise InputError(path, "is a directory with no .jld traffic-weaving trials")
        if layout is None:
            raise InputError(path, "not a traffic-weaving file (JLD/HDF5, NPZ with car1/car2, or CSV with columns "
                                   f"{', '.join(CSV_COLUMNS[:4])}, ...)")
    readers = {"jld": read_jld, "jld-dir": read_jld_dir, "npz": read_npz, "csv": read_csv}
    if layout not in readers:
        raise ValueError(f"unknown traffic-weaving layout {layout!r}; choose one of {sorted(readers)} or 'auto'")
    return readers[layout](path), layout


# --------------------------------------------------------------------------- normalized frame


def trials_to_frame(trials: Sequence[Trial], wheelbase: float, centre_offset: float = REF_TO_CENTRE):
    """Normalized agent-state frame (docs/design.md §8) of the trials, plus warning counts.

    Returns ``(frame, counts)``; ``counts`` has ``off_road_rows`` (lane null) and
    ``low_speed_rows`` (heading held from a moving row, steer 0: see :func:`_fill_low_speed`).
    """
    import polars as pl

    columns: dict[str, list[np.ndarray]] = {k: [] for k in
        ("log_id", "agent_id", "frame", "t", "x", "y", "heading", "speed", "accel", "steer", "lane")}
    low_speed = 0
    for trial in trials:
        for agent, states in zip(AGENT_IDS, (trial.car1, trial.car2), strict=True):
            n = len(states)
            x, y, xd, yd, xdd, ydd = states.T
            ctl = _fill_low_speed(infer_controls(xd, yd, xdd, ydd, wheelbase), xdd, ydd)
            low_speed += int(ctl.pop("low_speed"))
            # the reference point sits on the rear axle; shift to the box centre along the heading
            heading = ctl["heading"]
            cx, cy = x + centre_offset * np.cos(heading), y + centre_offset * np.sin(heading)
            columns["log_id"].append(np.full(n, trial.name, dtype=object))
            columns["agent_id"].append(np.full(n, agent, np.int64))
            columns["frame"].append(np.arange(n, dtype=np.int64))
            columns["t"].append(np.arange(n, dtype=np.float64) * trial.dt)
            columns["x"].append(cx)
            columns["y"].append(cy)
            for k in ("heading", "speed", "accel", "steer"):
                columns[k].append(ctl[k])
            columns["lane"].append(lane_of(cy))
    cat = {k: np.concatenate(v) if v else np.zeros(0) for k, v in columns.items()}
    frame = pl.DataFrame({
        "log_id": pl.Series(cat["log_id"].astype(str), dtype=pl.String),
        "agent_id": pl.Series(cat["agent_id"], dtype=pl.Int64),
        "frame": pl.Series(cat["frame"], dtype=pl.Int64),
        "t": pl.Series(cat["t"], dtype=pl.Float64),
        **{k: pl.Series(cat[k], dtype=pl.Float64) for k in ("x", "y", "heading", "speed", "accel", "steer")},
        "lane": pl.Series(cat["lane"], dtype=pl.Int64),
    }).with_columns(
        pl.when(pl.col("lane") > 0).then(pl.col("lane")).otherwise(None).alias("lane"),
        pl.lit(CAR_LENGTH).alias("length"),
        pl.lit(CAR_WIDTH).alias("width"),
    ).sort("log_id", "agent_id", "frame")
    counts = {
        "off_road_rows": int(frame["lane"].null_count()),
        "low_speed_rows": low_speed,
    }
    return frame, counts


def read_traffic_weaving(path: str | Path, layout: str = "auto", spec=None, centre_offset: float = REF_TO_CENTRE,
                         min_steps: int = 1):
    """Read traffic-weaving trials into ``(frame, meta)``, checked by :mod:`.plausibility` (its
    counts in ``meta["warnings"]``; :func:`loganalytics.io.import_log` also returns the lines).

    ``spec`` (ConceptSpec, dict or None) supplies the wheelbase of the steering inference.
    ``min_steps``: trials shorter than this are an InputError naming the file and trial
    (the CVAE needs its history length plus one).
    """
    log = import_traffic_weaving(path, layout, spec, centre_offset, min_steps)
    return log.frame, log.meta


def import_traffic_weaving(path: str | Path, layout: str = "auto", spec=None, centre_offset: float = REF_TO_CENTRE,
                           min_steps: int = 1):
    """:func:`read_traffic_weaving` as an :class:`~loganalytics.io.ImportedLog` (its ``warnings``: the lines)."""
    from loganalytics.io import plausibility

    return plausibility.apply(_import(path, layout, spec, centre_offset, min_steps), path)


def _import(path: str | Path, layout: str = "auto", spec=None, centre_offset: float = REF_TO_CENTRE,
            min_steps: int = 1):
    """:func:`read_traffic_weaving` before the plausibility check, as an ImportedLog."""
    from loganalytics.io._ngsim import ImportedLog
    from loganalytics.io.frame import FRAME_UNITS
    from loganalytics.spec import as_spec

    path = Path(path)
    spec = as_spec(spec)
    trials, layout = read_trials(path, layout)
    short = [t for t in trials if len(t.car1) < min_steps]
    if short:
        raise InputError(short[0].source, f"trial {short[0].name!r} has {len(short[0].car1)} steps, fewer than the "
                                          f"{min_steps} needed (history length + 1)")
    names = [t.name for t in trials]
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})
        raise InputError(path, f"duplicate trial name(s) {dup[:3]}")
    frame, counts = trials_to_frame(trials, spec.wheelbase, centre_offset)
    meta = {
        "source": str(path),
        "format": FORMAT_NAMES["jld" if layout == "jld-dir" else layout],
        "content_sha256": content_sha256(path, "*.jld"),
        "n_logs": len(trials),
        "units": dict(FRAME_UNITS),
        "dt": sorted({t.dt for t in trials}),
        "frame_convention": "VTD simulator frame: x along the road in the direction of travel, y to the left "
                            "(right-handed, z up); no axis flipped",
        "position_reference": f"bounding-box centre = recorded rear-axle reference point + {centre_offset} m "
                              "along heading",
        "agents": {"1": "car1 (robot: planner or scripted policy)", "2": "car2 (human driver)"},
        "lane_meanings": {"1": "upper lane, left of travel (y in (-4, -1] m, centre -1.834)",
                          "2": "lower lane, right of travel (y in [-8, -4] m, centre -6.094)",
                          "null": "off the road (y outside [-8, -1] m)"},
        "control_inference": "closed form from recorded xd, yd, xdd, ydd: heading=atan2(yd,xd), speed=hypot(xd,yd), "
                             "accel=(xd xdd + yd ydd)/v, yaw_rate=(xd ydd - yd xdd)/v^2, steer=yaw_rate L/v",
        "wheelbase": spec.wheelbase,
        "smoothing": None,
        "vehicle_size": {"length": CAR_LENGTH, "width": CAR_WIDTH},
        "warnings": counts,
        "logs": {t.name: {"site": "traffic-weaving (VTD simulator)", "steps": len(t.car1)} for t in trials},
    }
    from loganalytics.io.frame import frame_summary, validate_frame

    frame = validate_frame(frame, path)  # the frame contract: finite, plausible speeds/accelerations, unique keys
    meta.update(frame_summary(frame))
    return ImportedLog(frame=frame, meta=meta)


# --------------------------------------------------------------------------- registry


def _register() -> None:
    """Register the three layouts with the IO format registry (loganalytics.io)."""
    from loganalytics import io

    def make(layouts: Iterable[str], name: str, description: str):
        def sniff_fn(path, head: bytes) -> bool:
            return sniff(path, head) in layouts

        def read_fn(path, **options: Any):
            return _import(path, layout="auto", **_known(options))  # import_log applies the plausibility check

        return io.Reader(name, sniff_fn, read_fn, description)

    io.register_reader(make(("jld", "jld-dir"), FORMAT_NAMES["jld"],
                            "traffic-weaving trial, Julia JLD/HDF5 (car1, car2)"))
    io.register_reader(make(("npz",), FORMAT_NAMES["npz"],
                            "traffic-weaving trials, padded NPZ (car1, car2, traj_lengths)"))
    io.register_reader(make(("csv",), FORMAT_NAMES["csv"], "traffic-weaving trials, CSV (trial, step, t, x1..ydd2)"))


def _known(options: Mapping[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in options.items() if k in ("spec", "centre_offset", "min_steps") and v is not None}


_register()
