"""Random corruption of valid files never produces a traceback: a correct load or InputError.

Each reader gets a valid small file made from the real excerpts; hypothesis applies 1-3 random
mutations (byte flips, truncation, line drops/duplications, a field replaced by garbage, random
bytes inserted) and the import must either raise InputError or succeed with a load that passes the
checks of :mod:`fuzz.targets`: MCAP and frame parquet (CRCs, digest) give exactly the original
frame and metadata; text logs pass the frame contract, count their plausibility findings and keep
every intact line's row and vehicle (:mod:`fuzz.lines`). A few examples run through the CLI to check
the one-line / exit-2 contract.
Default run: 60 examples per layout from :func:`fuzz.mutations.seeded_cases` (the same whichever
hypothesis version is installed); ``pytest -m fuzz`` runs 2,000 hypothesis examples each.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings

from fuzz import targets
from fuzz.mutations import apply as mutate
from fuzz.mutations import mutations, seeded_cases
from io_fixtures import PEACH, raw_subset, tidy_subset
from loganalytics import io
from loganalytics.cli import main
from loganalytics.errors import InputError

# The reliability suite's shared corruption kit, restricted to the edits of a text log.
TEXT_LOG_OPS = ("flip", "truncate", "drop", "dup", "field", "insert")


@pytest.fixture(scope="module")
def corpus(tmp_path_factory):
    d = tmp_path_factory.mktemp("fuzz-corpus")
    small_peach = d / "peach.csv"
    small_peach.write_bytes(b"".join(PEACH.read_bytes().splitlines(keepends=True)[:120]))
    tidy = tidy_subset(d, frames=15)
    frame = io.read_log(tidy)
    files = {
        "ngsim-raw": raw_subset(d, frames=15),
        "ngsim-raw-aligned": raw_subset(d, frames=15, aligned=True, name="aligned.txt"),
        "ngsim-tidy": tidy,
        "ngsim-dtg": small_peach,
        "mcap": io.write_frame(frame, {"source": "fuzz"}, d / "f.mcap"),
        "frame": io.write_frame(frame, {"source": "fuzz"}, d / "f.parquet"),
    }
    return {k: (p, p.read_bytes(), io.import_log(p)) for k, p in files.items()}


def _check(layout: str):
    return targets._check_same_log if layout in ("mcap", "frame") else targets._check_text_log(layout)


def check_one(tmp: Path, name: str, data: bytes, fmt: str, layout: str, original) -> None:
    path = tmp / name
    path.write_bytes(data)
    src, src_data, src_log = original
    for form in ("auto", fmt):
        try:
            log = io.import_log(path, form)
        except InputError as exc:
            assert "\n" not in str(exc)
            continue
        _check(layout)(log, targets.Original(src, src_data, src_log, data, path))


LAYOUTS = ["ngsim-raw", "ngsim-raw-aligned", "ngsim-tidy", "ngsim-dtg", "mcap", "frame"]


def _fuzz(corpus, tmp_path_factory, layout, ops):
    path, data, _ = corpus[layout]
    fmt = "ngsim-raw" if layout.startswith("ngsim-raw") else layout
    check_one(tmp_path_factory.getbasetemp(), f"case-{layout}{path.suffix}", mutate(data, ops), fmt, layout,
              corpus[layout])


@pytest.mark.parametrize("layout", LAYOUTS)
def test_corruption_never_crashes(corpus, tmp_path_factory, layout):
    for ops in seeded_cases(f"io-fuzz:{layout}", 60, TEXT_LOG_OPS):
        _fuzz(corpus, tmp_path_factory, layout, ops)


@pytest.mark.fuzz
@pytest.mark.parametrize("layout", LAYOUTS)
@settings(max_examples=2000, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(ops=mutations(TEXT_LOG_OPS))
def test_corruption_never_crashes_long(corpus, tmp_path_factory, layout, ops):
    _fuzz(corpus, tmp_path_factory, layout, ops)


@pytest.mark.parametrize("layout", LAYOUTS)
@pytest.mark.parametrize("case", range(5))
def test_cli_contract_under_corruption(corpus, tmp_path_factory, capsys, layout, case):
    ops = list(seeded_cases(f"io-cli-fuzz:{layout}", 5, TEXT_LOG_OPS))[case]
    path, data, _ = corpus[layout]
    base = tmp_path_factory.getbasetemp()
    src = base / f"cli-{layout}{path.suffix}"
    src.write_bytes(mutate(data, ops))
    out = base / f"cli-{layout}.parquet"
    if out.exists():
        out.unlink()
    code = main(["import", str(src), "--out", str(out)])
    _, err = capsys.readouterr()
    errors = [ln for ln in err.splitlines() if ln.startswith("error:")]
    assert code in (0, 2), err
    if code == 2:
        assert len(err.strip().splitlines()) == 1 and len(errors) == 1 and "Traceback" not in err
        assert not out.exists()
    else:
        assert out.exists() and not errors
