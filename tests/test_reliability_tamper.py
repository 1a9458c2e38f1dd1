"""Scored files are tamper-evident: rows changed after writing are refused by every reader.

Issue 14: a scored parquet rewritten with every ``unsafe_*`` cleared (page CRCs recomputed, so
pyarrow reads it without complaint) was reported as 100 % safe, showed 0 onsets in the timeline,
and ``--resume`` carried the forged rows into a new file. Scored files now record a digest of each
column chunk's bytes per row group (format version 2); ``ScoredFile`` verifies the chunks it
decodes on every read path (report, timeline, resume, ``read_scored``).

The forger here uses the tool's own encoder and concatenator, so the forged file has the same
schema, row groups and footer metadata as the original and valid page CRCs: only the digests
can tell. A forger who also recomputes the digests is *not* detected (integrity, not
authentication); the last test pins that limit down so the documentation stays honest.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import polars as pl
import pyarrow.parquet as pq
import pytest

from _score_fixtures import agent_frame, frame_file, tables_dir
from loganalytics import score
from loganalytics.cli import main
from loganalytics.digest import chunk_digest
from loganalytics.errors import InputError
from loganalytics.parquet_concat import Concatenator
from loganalytics.score.columns import DIGEST_KEY, METADATA_KEY
from loganalytics.score.writer import digest_record, encode_chunk


def _clear_unsafe(frame: pl.DataFrame) -> pl.DataFrame:
    """Every unsafe_* flag that is set, cleared (nulls stay null): the forged "all safe" file."""
    return frame.with_columns(pl.when(pl.col(c).is_not_null()).then(False).alias(c)
                              for c in frame.columns if c.startswith("unsafe_"))


def _forge(path: Path, out: Path, edit: Callable[[pl.DataFrame], pl.DataFrame], *, recompute: bool = False,
           footer: Callable[[dict], dict] | None = None) -> Path:
    """Rewrite the scored file at ``path`` into ``out`` with ``edit`` applied to every row group, keeping its
    footer metadata and row digests verbatim (``recompute``: digests recomputed for the forged bytes;
    ``footer``: a further edit of the key-value entries)."""
    groups = list(score.ScoredFile(path).row_groups())
    kv = dict(pq.read_metadata(path).metadata)
    with open(out, "wb") as fh:
        cat = Concatenator(fh, chunk_digest)
        for group in groups:
            cat.append(encode_chunk(edit(group)))
        entries = {METADATA_KEY: kv[METADATA_KEY], DIGEST_KEY: kv[DIGEST_KEY]}
        if recompute:
            entries[DIGEST_KEY] = json.dumps(digest_record(cat, kv[METADATA_KEY])).encode()
        if footer is not None:
            entries = footer(entries)
        cat.finish(entries)
    return out


@pytest.fixture(scope="module")
def scored(tmp_path_factory):
    """A fleet of two logs scored with several row groups per log, and the tables."""
    root = tmp_path_factory.mktemp("tamper")
    tables = tables_dir(root / "tables")
    logs = [frame_file(root / f"log{k}.parquet", agent_frame(seed=k, log_id=f"log{k}")) for k in range(2)]
    out = root / "scored.parquet"
    score.write_scored(logs, out, tables_dir=tables, chunk_frames=10)
    frame, _ = score.read_scored(out)
    assert frame.height > 0 and frame["unsafe_wc_hj"].sum() > 0  # there is something to hide
    assert score.ScoredFile(out).num_row_groups >= 4
    return root, tables, logs, out


def _lines(capfd) -> tuple[list[str], list[str]]:
    out, err = capfd.readouterr()
    return out.splitlines(), err.splitlines()


def test_the_forgery_is_real_page_crcs_pass_and_the_rows_say_all_safe(scored, tmp_path):
    _, _, _, out = scored
    forged = _forge(out, tmp_path / "forged.parquet", _clear_unsafe)
    plain = pq.read_table(forged, page_checksum_verification=True)  # every page CRC is valid
    assert plain.num_rows == pq.read_metadata(out).num_rows
    assert sum(pl.from_arrow(plain.replace_schema_metadata(None))["unsafe_wc_hj"].fill_null(False)) == 0
    assert pq.read_metadata(forged).metadata == pq.read_metadata(out).metadata  # footer entries unchanged


@pytest.mark.parametrize("read", ["read", "read_filtered", "row_groups", "row_groups_of_one_log", "one_column"])
def test_every_read_path_refuses_the_forged_rows(scored, tmp_path, read):
    _, _, _, out = scored
    forged = score.ScoredFile(_forge(out, tmp_path / "forged.parquet", _clear_unsafe))
    calls = {
        "read": lambda: forged.read(),
        "read_filtered": lambda: forged.read(filters=[("log_id", "=", "log1")]),
        "row_groups": lambda: list(forged.row_groups()),
        "row_groups_of_one_log": lambda: list(forged.row_groups(["frame", "unsafe_wc_hj"], log_id="log1")),
        "one_column": lambda: forged.read(["unsafe_brake"]),
    }
    with pytest.raises(InputError, match=r"modified after it was written \(row group \d+, column unsafe_"):
        calls[read]()


def test_columns_that_were_not_changed_still_read(scored, tmp_path):
    """The digests are per column chunk: a read of untouched columns verifies and succeeds."""
    _, _, _, out = scored
    forged = score.ScoredFile(_forge(out, tmp_path / "forged.parquet", _clear_unsafe))
    assert forged.read(["log_id", "frame", "value_wc_hj"]).equals(score.read_scored(out, ["log_id", "frame",
                                                                                         "value_wc_hj"])[0])


def test_report_and_timeline_refuse_the_forged_file_with_one_line(scored, tmp_path, capfd):
    _, tables, logs, out = scored
    forged = _forge(out, tmp_path / "forged.parquet", _clear_unsafe)
    capfd.readouterr()
    assert main(["report", str(forged), "--tables", str(tables), "--out", str(tmp_path / "rep")]) == 2
    _, err = _lines(capfd)
    assert len(err) == 1 and err[0].startswith(f"error: {forged}: scored file was modified"), err
    assert not (tmp_path / "rep").exists()
    assert main(["timeline", str(forged), "--log", str(logs[1]), "--log-id", "log1",
                 "--save", str(tmp_path / "t.rrd")]) == 2
    _, err = _lines(capfd)
    assert len(err) == 1 and err[0].startswith(f"error: {forged}: scored file was modified"), err
    assert not (tmp_path / "t.rrd").exists()


def test_resume_does_not_carry_forged_rows_into_a_new_file(scored, tmp_path, capfd):
    _, tables, logs, out = scored
    target = _forge(out, tmp_path / "scored.parquet", _clear_unsafe)
    before = target.read_bytes()
    capfd.readouterr()
    code = main(["score", *map(str, logs), "--tables", str(tables), "--chunk-frames", "10", "--resume",
                 "--out", str(target), "--no-progress"])
    _, err = _lines(capfd)
    assert code == 2 and len(err) == 1 and "cannot resume" in err[0] and "modified after" in err[0], err
    assert target.read_bytes() == before  # the forged file is left as it was, not laundered into a new one


@pytest.mark.parametrize("case, message", [
    ("digests removed", "row digests are missing"),
    ("metadata edited", "metadata does not match its digest"),
    ("row digests edited", r"row group 0, column log_id: the content digest does not match"),
    ("old format version", "carries no row digests"),
])
def test_footer_edits_are_refused_at_open(scored, tmp_path, case, message):
    _, _, _, out = scored

    def edit(entries: dict) -> dict:
        meta, record = json.loads(entries[METADATA_KEY]), json.loads(entries[DIGEST_KEY])
        if case == "digests removed":
            return {METADATA_KEY: entries[METADATA_KEY]}
        if case == "metadata edited":
            meta["pair_states"] += 1
        elif case == "row digests edited":
            record["row_groups"][0][1] = "0" * 32
        else:
            meta["format_version"] = 1
        return {METADATA_KEY: json.dumps(meta, sort_keys=True).encode(), DIGEST_KEY: json.dumps(record).encode()}

    forged = _forge(out, tmp_path / "forged.parquet", lambda f: f, footer=edit)
    with pytest.raises(InputError, match=message):
        score.read_scored(forged)


def test_rows_dropped_from_a_row_group_are_refused(scored, tmp_path):
    _, _, _, out = scored
    forged = _forge(out, tmp_path / "forged.parquet", lambda f: f.head(max(0, f.height - 1)))
    with pytest.raises(InputError, match=r"row group 0 holds \d+ rows, \d+ were written"):
        score.read_scored(forged)


def test_a_forger_who_recomputes_the_digests_is_not_detected(scored, tmp_path):
    """The documented limit: the digests are integrity, not authentication. Whoever rewrites the rows
    and recomputes the (public) digest record produces a file every reader accepts."""
    _, _, _, out = scored
    forged = _forge(out, tmp_path / "forged.parquet", _clear_unsafe, recompute=True)
    frame, _ = score.read_scored(forged)
    assert frame["unsafe_wc_hj"].fill_null(False).sum() == 0


def test_the_digests_are_a_function_of_the_rows(scored, tmp_path):
    """Scoring the same logs again gives the same bytes; in the other order (the parts are then moved into
    key order at the end) the same row digests (the metadata lists the logs in argument order)."""
    _, tables, logs, out = scored
    again, swapped = tmp_path / "again.parquet", tmp_path / "swapped.parquet"
    score.write_scored(logs, again, tables_dir=tables, chunk_frames=10)
    assert again.read_bytes() == out.read_bytes()
    score.write_scored(logs[::-1], swapped, tables_dir=tables, chunk_frames=10)

    def row_digests(path):
        return json.loads(pq.read_metadata(path).metadata[DIGEST_KEY])["row_groups"]

    assert row_digests(swapped) == row_digests(out) and len(row_digests(out)) >= 4
