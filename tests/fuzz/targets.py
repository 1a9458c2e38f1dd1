"""Every reader as a fuzz target: what to mutate, how to load it, and what a successful load must satisfy.

``Target.run(path)`` loads the (possibly corrupted) input in-process and returns ``"ok"`` or
``"error"``; it raises AssertionError when the contract is broken: an exception other than
:class:`InputError`, an error message that is not one line, or a load that "succeeds" with a result
that fails its check: for formats with integrity (MCAP CRCs, frame digest, NPZ zip CRCs, value
tables, scored parquet, checksummed JSON, CVAE checkpoints) any difference from the original; for
text logs and HDF5 the frame contract, counted plausibility findings and (text) the line-by-line
guarantees of :mod:`.lines`.
"""

from __future__ import annotations

import dataclasses
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from loganalytics.errors import InputError

from . import corpus, lines
from .mutations import BINARY_OPS, OPS


@dataclasses.dataclass(frozen=True)
class Target:
    name: str
    build: Callable[[Path], Path]           # writes the valid input, returns its path (file or directory)
    load: Callable[[Path], Any]             # the reader under test
    check: Callable[[Any, Original], None]  # schema check of a successful load (AssertionError if wrong)
    ops: tuple[str, ...] = OPS
    member: str | None = None               # for directory inputs: the file inside that is mutated
    cli: tuple[str, ...] | None = None      # CLI argv template ({path}, {out}) exercising the same reader

    def run(self, path: Path, original: Original) -> str:
        try:
            result = self.load(path)
        except InputError as exc:
            assert "\n" not in str(exc) and str(exc).strip(), f"{self.name}: error message is not one line: {exc!r}"
            return "error"
        self.check(result, original)
        return "ok"


@dataclasses.dataclass
class Original:
    """The valid input (its path, bytes and what loading it gives) and the case being run (the
    mutated bytes and where they were written), for comparisons."""

    path: Path
    data: bytes
    loaded: Any
    current: bytes = b""
    case_path: Path | None = None


# -- loaders and checks ------------------------------------------------------------------------
def _import(fmt: str):
    def load(path: Path):
        from loganalytics import io

        return io.import_log(path, fmt)

    return load


def _check_log(result, original) -> None:
    """What every successful import must satisfy: the frame contract, and its plausibility findings
    counted (every kind in ``meta["warnings"]``, agreeing with ``meta["plausibility"]``, and one
    warning line per non-zero kind). The thresholds themselves are checked against hand-computed
    cases in tests/test_io_plausibility.py; re-running the same check here would prove nothing."""
    from loganalytics.io import plausibility
    from loganalytics.io.frame import validate_frame

    assert result.frame.height > 0
    validate_frame(result.frame)  # raises InputError (a test failure here) if the frame breaks the contract
    assert isinstance(result.meta, dict) and result.meta.get("format")
    counts = {k: result.meta["warnings"][k] for k in plausibility.KINDS}
    assert counts == result.meta["plausibility"]["counts"], "plausibility findings not counted"
    flagged = [w for w in result.warnings if any(f": {n} " in w for n in counts.values() if n)]
    assert len(flagged) >= sum(1 for n in counts.values() if n), f"a plausibility count without its line: {counts}"


def _check_text_log(layout: str):
    """Text logs (no integrity): the contract, and the line-by-line guarantees of :mod:`.lines`."""
    def check(result, original) -> None:
        _check_log(result, original)
        lines.check_intact_lines(layout, original.data, original.current, result)

    return check


#: Import metadata that describes the file rather than its content (a corrupted copy's name and hash).
_FILE_KEYS = frozenset({"source", "content_sha256"})


def _check_same_log(result, original) -> None:
    """Formats with integrity (MCAP CRCs, frame digest and page CRCs, NPZ zip CRCs): a corrupted file
    that loads gives exactly the original frame and metadata."""
    _check_log(result, original)
    want = original.loaded
    assert result.frame.equals(want.frame), "a corrupted file loaded with a different frame"
    assert _content_meta(result.meta) == _content_meta(want.meta), "a corrupted file loaded with different metadata"
    assert result.warnings == [w.replace(str(original.path), str(original.case_path)) for w in want.warnings]


def _content_meta(meta: dict) -> dict:
    return {k: v for k, v in meta.items() if k not in _FILE_KEYS}


def _load_table(path: Path):
    from loganalytics import tables

    return tables.load(path)


def _check_table(table, original) -> None:
    # the checksum covers values and header: a load that succeeds must be the original table
    assert table.checksum == original.loaded.checksum, "a corrupted table loaded with a different checksum"
    np.testing.assert_array_equal(table.values, original.loaded.values)
    assert [a.tolist() for a in table.axes] == [a.tolist() for a in original.loaded.axes]


def _load_params(path: Path):
    from loganalytics.hocbf import load_params

    return load_params(path)


def _check_params(params, original) -> None:
    from loganalytics.hocbf import validate_params

    validate_params(params)
    # hand-written files may omit the checksum; with it present, only the original content loads
    if b'"checksum"' in original.current:
        assert {k: params[k] for k in ("family", "alpha1", "alpha2")} == \
            {k: original.loaded[k] for k in ("family", "alpha1", "alpha2")}, "a checksummed parameter file changed"


def _load_cvae(path: Path):
    from loganalytics.learn import cvae

    return cvae.load(path)


def _check_cvae(model, original) -> None:
    import jax

    same = jax.tree_util.tree_all(jax.tree_util.tree_map(lambda a, b: bool(np.array_equal(a, b)), model.params,
                                                         original.loaded.params))
    assert same, "corrupted CVAE parameters loaded"
    assert model.config == original.loaded.config


def _load_scored(path: Path):
    from loganalytics import score

    return score.read_scored(path)


def _check_scored(result, original) -> None:
    frame, meta = result
    want, _ = original.loaded
    # page CRCs are verified on read: a load that succeeds must give the original rows
    assert frame.equals(want), "a corrupted scored file loaded with different rows"
    assert meta["concepts"]


def _targets() -> dict[str, Target]:
    out: dict[str, Target] = {}
    for name, fmt in (("ngsim-tidy", "ngsim-tidy"), ("ngsim-raw", "ngsim-raw"), ("ngsim-raw-aligned", "ngsim-raw"),
                      ("ngsim-dtg", "ngsim-dtg")):
        out[name] = Target(name, corpus.BUILDERS[name], _import("auto"), _check_text_log(name),
                           cli=("import", "{path}", "--out", "{out}.parquet"))
        out[name + "@" + fmt] = Target(name + "@" + fmt, corpus.BUILDERS[name], _import(fmt), _check_text_log(name))
    for name in ("mcap", "frame", "tw-npz"):
        out[name] = Target(name, corpus.BUILDERS[name], _import("auto"), _check_same_log, ops=BINARY_OPS,
                           cli=("import", "{path}", "--out", "{out}.parquet"))
    # HDF5 without checksums: a flipped data byte changes a value undetectably (docs/reliability.md)
    out["tw-jld"] = Target("tw-jld", corpus.BUILDERS["tw-jld"], _import("auto"), _check_log, ops=BINARY_OPS,
                           cli=("import", "{path}", "--out", "{out}.parquet"))
    out["tw-csv"] = Target("tw-csv", corpus.BUILDERS["tw-csv"], _import("auto"), _check_text_log("tw-csv"),
                           cli=("import", "{path}", "--out", "{out}.parquet"))
    out["value-table"] = Target("value-table", corpus.table_file, _load_table, _check_table, ops=BINARY_OPS,
                                cli=("tables", "info", "{path}"))
    out["hocbf-params"] = Target("hocbf-params", corpus.params_json, _load_params, _check_params)
    out["cvae-json"] = Target("cvae-json", corpus.cvae_dir, _load_cvae, _check_cvae, member="cvae.json")
    out["cvae-msgpack"] = Target("cvae-msgpack", corpus.cvae_dir, _load_cvae, _check_cvae, ops=BINARY_OPS,
                                 member="cvae.msgpack")
    out["scored"] = Target("scored", corpus.scored_parquet, _load_scored, _check_scored, ops=BINARY_OPS,
                           cli=("report", "{path}", "--out", "{out}"))
    return out


TARGETS = _targets()


class Workspace:
    """One target's valid input plus a scratch copy that each fuzz case overwrites."""

    def __init__(self, target: Target, root: Path):
        self.target = target
        root.mkdir(parents=True, exist_ok=True)
        built = target.build(root)
        self.original_path = built
        self.case_path = root / ("case-" + built.name)
        if built.is_dir():
            shutil.copytree(built, self.case_path, dirs_exist_ok=True)
            data = (built / target.member).read_bytes()
        else:
            data = built.read_bytes()
        self.original = Original(built, data, target.load(built), data, self.case_path)

    def write(self, data: bytes) -> Path:
        """Put ``data`` where the reader will look and return the path to load."""
        if self.original_path.is_dir():
            (self.case_path / self.target.member).write_bytes(data)
        else:
            self.case_path.write_bytes(data)
        self.original.current = data
        return self.case_path
