"""The shipped value tables are checked against ``manifest.json`` when loaded (issue 14).

A table replaced in the shipped directory (or edited with its checksum recomputed) is not the
table that was built and verified; scoring with the defaults refuses it, naming the file.
"""

from __future__ import annotations

import json
import shutil

import pytest

from fuzz import corpus
from loganalytics import tables
from loganalytics.errors import InputError
from loganalytics.reach.manifest import write_manifest


@pytest.fixture
def shipped(tmp_path, monkeypatch):
    """A copy of a shipped-tables directory (two small tables and their manifest) as the default."""
    directory = tmp_path / "value_tables"
    for concept in ("brake", "constant"):
        tables.save(corpus.value_table(concept), directory)
    write_manifest(directory)
    monkeypatch.setenv("LOGANALYTICS_TABLES", str(directory))
    assert tables.default_dir().resolve() == directory.resolve()
    return directory


def test_the_shipped_tables_load_when_they_match_their_manifest(shipped):
    assert tables.load_dir(tables.default_dir()).keys() == {"brake", "constant"}


def test_a_replaced_shipped_table_is_refused(shipped):
    tables.save(corpus.value_table("brake", shift=0.5), shipped)  # a valid table, another checksum
    with pytest.raises(InputError, match="brake.npz: has another checksum than manifest.json"):
        tables.load_dir(tables.default_dir())


def test_a_table_the_manifest_does_not_list_is_refused(shipped):
    manifest = json.loads((shipped / "manifest.json").read_text())
    del manifest["tables"]["constant"]
    (shipped / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(InputError, match="constant.npz: is not listed in manifest.json"):
        tables.load_dir(tables.default_dir())


def test_other_directories_are_not_held_to_a_manifest(shipped, tmp_path):
    other = tmp_path / "mine"
    shutil.copytree(shipped, other)
    tables.save(corpus.value_table("brake", shift=0.5), other)
    assert tables.load_dir(other).keys() == {"brake", "constant"}
