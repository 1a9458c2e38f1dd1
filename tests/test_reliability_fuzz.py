"""Fuzzing every reader: a corrupted input loads correctly or fails with the ``error:`` contract.

For each target in :data:`fuzz.targets.TARGETS` (the three NGSIM layouts, traffic-weaving
JLD/NPZ/CSV, MCAP, imported-frame parquet, value tables, learned-parameter JSON, CVAE checkpoints,
scored parquet) hypothesis draws 1-3 mutations of a small valid file (byte flips, truncation, line
drops/duplicates/swaps, junk fields, NaN/inf numbers, header damage, empty and header-only files)
and the in-process reader must either raise InputError with a one-line message or return a load
that is compared with the original (:mod:`fuzz.targets`): formats with integrity (MCAP CRCs, frame
digest, NPZ zip CRCs, value tables, scored parquet, checksummed JSON, CVAE checkpoints) must give
exactly the original; text logs must pass the frame contract, count their plausibility findings and
keep every intact line's row and vehicle (:mod:`fuzz.lines`); HDF5 (no checksums) the first two.
Identical mutated inputs are run once (the property is deterministic). A second set runs mutated
files through the CLI and checks exit status 2, one stderr line (file descriptor level, so a Rust
panic message counts), no traceback and no output file.

Default run: :data:`DEFAULT_CASES` per target drawn by :func:`fuzz.mutations.seeded_cases` (a pure
function of the target's name, so the cases are the same whichever hypothesis version is installed);
``pytest -m fuzz`` runs :data:`LONG_CASES` per target through hypothesis, with fresh randomness and
shrinking. Set ``LOGANALYTICS_FUZZ_COUNTS`` to a
file to collect the per-target tallies (JSON lines).
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings

from fuzz.mutations import BINARY_OPS, Mutation, apply, edge_bit_flips, mutations, seeded_cases
from fuzz.targets import TARGETS, Workspace

# Per-target example counts of the default run, sized so the whole file stays near 3 minutes on the
# shared 2-core machine: a fast reader costs ~6 ms per example; the NGSIM readers ~15-40 ms (about
# 30 polars queries per import); the CVAE JSON ~0.4 s (each parse that gets past the JSON builds a
# flax module), so those get fewer.
DEFAULT_CASES = {
    "ngsim-tidy": 600, "ngsim-raw": 600, "ngsim-raw-aligned": 400, "ngsim-dtg": 600,
    "mcap": 800, "frame": 600, "tw-csv": 2000, "tw-npz": 2000, "tw-jld": 800,
    "value-table": 2000, "hocbf-params": 2000, "cvae-json": 25, "cvae-msgpack": 2000, "scored": 2000,
}
LONG_CASES = 5000
CLI_CASES = 15

COUNTS_FILE = os.environ.get("LOGANALYTICS_FUZZ_COUNTS")


@pytest.fixture(scope="session")
def workspaces(tmp_path_factory):
    cache: dict[str, Workspace] = {}

    def get(name: str) -> Workspace:
        if name not in cache:
            cache[name] = Workspace(TARGETS[name], tmp_path_factory.mktemp(name.replace("@", "_")))
        return cache[name]

    return get


class Tally:
    """Runs mutated inputs through one workspace's reader, once per distinct input; counts outcomes."""

    def __init__(self, ws: Workspace):
        self.ws = ws
        self.seen: dict[str, str] = {}
        self.counts = {"examples": 0, "distinct": 0, "ok": 0, "error": 0}

    def __call__(self, muts: list[Mutation]) -> None:
        self.run(apply(self.ws.original.data, muts), f"mutations {muts!r} (replay with fuzz.mutations.apply)")

    def run(self, data: bytes, case: str) -> None:
        key = hashlib.sha256(data).hexdigest()
        self.counts["examples"] += 1
        if key not in self.seen:
            try:
                self.seen[key] = self.ws.target.run(self.ws.write(data), self.ws.original)
            except BaseException as exc:
                exc.add_note(f"{self.ws.target.name}: {case}")
                raise
            self.counts["distinct"] += 1
            self.counts[self.seen[key]] += 1


def run_seeded(ws: Workspace, n: int) -> dict[str, int]:
    """``n`` seeded cases (the same on every machine and hypothesis version), and for binary formats
    every low-bit flip in the file's first and last bytes; returns the outcome tally."""
    tally = Tally(ws)
    if ws.target.ops == BINARY_OPS:
        for offset, data in edge_bit_flips(ws.original.data):
            tally.run(data, f"low bit of byte {offset} flipped")
    for muts in seeded_cases(f"reader-fuzz:{ws.target.name}", n, ws.target.ops):
        tally(muts)
    return tally.counts


def run_hypothesis(ws: Workspace, n: int) -> dict[str, int]:
    """``n`` hypothesis examples with fresh randomness (a failure shrinks); returns the outcome tally."""
    tally = Tally(ws)
    settings(max_examples=n, deadline=None, database=None, suppress_health_check=list(HealthCheck))(
        given(muts=mutations(ws.target.ops))(tally))()
    return tally.counts


def _record(name: str, tally: dict[str, int]) -> None:
    print(f"fuzz {name}: {tally}")
    if COUNTS_FILE:
        with open(COUNTS_FILE, "a") as fh:
            fh.write(json.dumps({"target": name, **tally}) + "\n")


@pytest.mark.parametrize("name", sorted(DEFAULT_CASES))
def test_reader_fuzz(workspaces, name):
    tally = run_seeded(workspaces(name), DEFAULT_CASES[name])
    _record(name, tally)
    assert tally["examples"] >= DEFAULT_CASES[name]
    assert tally["error"] > 0  # the corruption reached the reader's checks


@pytest.mark.fuzz
@pytest.mark.parametrize("name", sorted(TARGETS))
def test_reader_fuzz_long(workspaces, name):
    tally = run_hypothesis(workspaces(name), LONG_CASES if name != "cvae-json" else LONG_CASES // 20)
    _record(name, tally)
    assert tally["error"] > 0


# -- the CLI contract --------------------------------------------------------------------------
CLI_TARGETS = sorted(n for n, t in TARGETS.items() if t.cli)


@pytest.mark.parametrize("name", CLI_TARGETS)
def test_cli_contract_under_corruption(workspaces, capfd, tmp_path, name):
    """Through ``main()``: status 0, or status 2 with exactly one ``error:`` line and no output."""
    from loganalytics.cli import main

    ws = workspaces(name)
    target = ws.target
    out = tmp_path / "out"
    codes = []

    def case(muts):
        path = ws.write(apply(ws.original.data, muts))
        argv = [a.format(path=path, out=out) for a in target.cli]
        outputs = [Path(a) for a in argv if a.startswith(str(out))]
        capfd.readouterr()
        code = main(argv)
        _, err = capfd.readouterr()
        codes.append(code)
        assert code in (0, 2), f"exit {code}: {err}"
        assert "Traceback" not in err and "panicked" not in err, err
        if code == 2:
            lines = err.strip().splitlines()
            assert len(lines) == 1 and lines[0].startswith("error: "), err
            assert not any(p.exists() for p in outputs), "an output file was left behind"
        for p in outputs:
            if p.is_dir():
                shutil.rmtree(p)
            elif p.exists():
                p.unlink()

    for muts in seeded_cases(f"cli-fuzz:{name}", CLI_CASES, target.ops):
        case(muts)
    assert 2 in codes


def test_default_fuzz_finds_a_reintroduced_reader_bug(workspaces, monkeypatch):
    """The default run must still find bugs: without the NPZ member check, zipfile's RuntimeError for an
    encrypted member (the bug hypothesis 6.173 found) escapes the reader, and the seeded run reports it."""
    from loganalytics import npz

    monkeypatch.setattr(npz, "check_members", lambda *args: None)
    with pytest.raises(RuntimeError, match="encrypted"):
        run_seeded(workspaces("tw-npz"), DEFAULT_CASES["tw-npz"])



def _mcap_crcs_ignored(mp) -> None:
    """Read every MCAP as if written without CRCs (the reader before issue 14)."""
    import dataclasses

    from mcap.records import Chunk, DataEnd

    for cls, field in ((Chunk, "uncompressed_crc"), (DataEnd, "data_section_crc")):
        mp.setattr(cls, "read", staticmethod(lambda stream, read=cls.read, field=field:
                                             dataclasses.replace(read(stream), **{field: 0})))


def _tidy_leaders_dropped_silently(mp) -> None:
    mp.setattr("loganalytics.io.ngsim_tidy._leaders_left_out", lambda *args: [])


@pytest.mark.parametrize("name,bug,found", [("mcap", _mcap_crcs_ignored, "a corrupted file loaded with different"),
                                            ("ngsim-tidy", _tidy_leaders_dropped_silently, "neither loaded nor named")])
def test_default_fuzz_finds_corrupted_loads(tmp_path, monkeypatch, name, bug, found):
    """The default run compares what loads with the original: with either issue-14 bug put back
    (MCAP without CRC checks, leaders dropped without a warning), the seeded run reports it."""
    bug(monkeypatch)
    with pytest.raises(AssertionError, match=found):
        run_seeded(Workspace(TARGETS[name], tmp_path / name), DEFAULT_CASES[name])
