"""Integrity of what the tool reads back: versions and checksums refuse damage; nothing unpickles.

For every checksummed artefact (value tables, learned-parameter JSON, CVAE checkpoints, scored
parquet) a flipped content byte, a truncated file and a future format version are each refused
with one InputError line that says what is wrong. A static check (AST, so comments and docstrings
do not count) fails on any pickle use in the package.
"""

from __future__ import annotations

import ast
import json
from pathlib import Path

import numpy as np
import pytest

from fuzz import corpus
from loganalytics.errors import InputError

PACKAGE = Path(__file__).resolve().parents[1] / "loganalytics"


def _refused(load, path: Path, *words: str, names: Path | None = None) -> str:
    """``load(path)`` raises one InputError line naming ``names`` (default ``path``) with one of ``words``."""
    with pytest.raises(InputError) as info:
        load(path)
    text = str(info.value)
    assert "\n" not in text and str((names or path).name) in text, text
    assert any(w in text.lower() for w in words), text
    return text


# -- value tables ------------------------------------------------------------------------------
def _table_with_header(src: Path, dst: Path, **changes) -> Path:
    with np.load(src, allow_pickle=False) as npz:
        header = json.loads(npz["header"].tobytes())
        values = npz["values"]
    header.update(changes)
    np.savez_compressed(dst, values=values, header=np.frombuffer(json.dumps(header).encode(), np.uint8))
    return dst


def test_table_value_edit_is_a_checksum_mismatch(tmp_path):
    from loganalytics import tables

    src = corpus.table_file(tmp_path)
    with np.load(src, allow_pickle=False) as npz:
        header, values = npz["header"], npz["values"].copy()
    values.flat[7] += 0.25  # one value changed, re-zipped cleanly: only the checksum can tell
    np.savez_compressed(tmp_path / "edited.npz", values=values, header=header)
    _refused(tables.load, tmp_path / "edited.npz", "checksum")


def test_table_flipped_byte_and_truncation_are_refused(tmp_path):
    from loganalytics import tables

    data = corpus.table_file(tmp_path).read_bytes()
    at = data.find(b"values.npy") + 60  # inside the values member's compressed bytes
    (tmp_path / "flip.npz").write_bytes(data[:at] + bytes([data[at] ^ 0x55]) + data[at + 1:])
    _refused(tables.load, tmp_path / "flip.npz", "corrupt", "checksum", "truncated", "not a readable")
    for cut in (10, len(data) // 3, len(data) - 5):
        (tmp_path / "cut.npz").write_bytes(data[:cut])
        _refused(tables.load, tmp_path / "cut.npz", "corrupt", "truncated", "not a readable")


def test_table_future_version_is_refused(tmp_path):
    from loganalytics import tables

    path = _table_with_header(corpus.table_file(tmp_path), tmp_path / "future.npz", format_version=99)
    _refused(tables.load, path, "newer", "version")


# -- learned-parameter JSON --------------------------------------------------------------------
def test_params_flip_truncation_and_future_version(tmp_path):
    from loganalytics.hocbf import load_params

    path = corpus.params_json(tmp_path)
    text = path.read_text()
    (tmp_path / "flip.json").write_text(text.replace("1.5", "1.6", 1))
    _refused(load_params, tmp_path / "flip.json", "checksum")
    (tmp_path / "cut.json").write_text(text[: len(text) // 2])
    _refused(load_params, tmp_path / "cut.json", "json")
    body = json.loads(text)
    body["format_version"] = 2
    (tmp_path / "future.json").write_text(json.dumps(body))
    _refused(load_params, tmp_path / "future.json", "version")


# -- CVAE checkpoints --------------------------------------------------------------------------
@pytest.fixture(scope="module")
def cvae_model(tmp_path_factory):
    return corpus.cvae_dir(tmp_path_factory.mktemp("cvae"))


def test_cvae_flip_truncation_and_future_version(tmp_path, cvae_model):
    import shutil

    from loganalytics.learn import cvae

    for case in ("flip", "cut", "future"):
        model = shutil.copytree(cvae_model, tmp_path / case)
        blob = (model / "cvae.msgpack").read_bytes()
        if case == "flip":
            (model / "cvae.msgpack").write_bytes(blob[:100] + bytes([blob[100] ^ 1]) + blob[101:])
            _refused(cvae.load, model, "checksum", names=model / "cvae.msgpack")
        elif case == "cut":
            (model / "cvae.msgpack").write_bytes(blob[:-10])
            _refused(cvae.load, model, "checksum", names=model / "cvae.msgpack")
        else:
            meta = json.loads((model / "cvae.json").read_text())
            meta["format_version"] = 99
            (model / "cvae.json").write_text(json.dumps(meta))
            _refused(cvae.load, model, "version", names=model / "cvae.json")


# -- scored parquet ----------------------------------------------------------------------------
def test_scored_flip_truncation_and_future_version(tmp_path):
    import pyarrow.parquet as pq

    from loganalytics import score

    def load(p):
        return score.read_scored(p)

    path = corpus.scored_parquet(tmp_path)
    data = path.read_bytes()
    first_page = 4 + 40  # inside the first column chunk's data page, past its header
    flipped = data[:first_page] + bytes([data[first_page] ^ 0xFF]) + data[first_page + 1:]
    (tmp_path / "flip.parquet").write_bytes(flipped)
    _refused(load, tmp_path / "flip.parquet", "corrupt", "not a readable")
    for cut in (8, len(data) // 2, len(data) - 3):
        (tmp_path / "cut.parquet").write_bytes(data[:cut])
        _refused(load, tmp_path / "cut.parquet", "corrupt", "not a readable", "truncated")
    table = pq.read_table(path)
    meta = json.loads(pq.read_metadata(path).metadata[score.METADATA_KEY])
    meta["format_version"] = score.SCORED_FORMAT_VERSION + 1
    pq.write_table(table.replace_schema_metadata({score.METADATA_KEY: json.dumps(meta).encode()}),
                   tmp_path / "future.parquet")
    _refused(load, tmp_path / "future.parquet", "newer")


# -- no pickle anywhere ------------------------------------------------------------------------
PICKLE_MODULES = {"pickle", "cPickle", "cloudpickle", "dill", "marshal", "shelve", "joblib", "_pickle"}


def pickle_uses(source: str) -> list[str]:
    """Pickle uses in Python ``source``: imports of pickling modules, ``allow_pickle=True``,
    ``np.load``/``numpy.load`` without ``allow_pickle=False``, ``torch.load``, ``pd.read_pickle``."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found += [f"import {a.name}" for a in node.names if a.name.split(".")[0] in PICKLE_MODULES]
        elif isinstance(node, ast.ImportFrom) and (node.module or "").split(".")[0] in PICKLE_MODULES:
            found.append(f"from {node.module} import ...")
        elif isinstance(node, ast.Call):
            name = ast.unparse(node.func)
            kw = {k.arg: k.value for k in node.keywords}
            given = kw.get("allow_pickle")
            if given is not None and not (isinstance(given, ast.Constant) and given.value is False):
                found.append(f"{name}(allow_pickle={ast.unparse(kw['allow_pickle'])})")
            elif name in ("np.load", "numpy.load") and "allow_pickle" not in kw:
                found.append(f"{name}(...) without allow_pickle=False")
            elif name in ("torch.load", "pd.read_pickle", "pandas.read_pickle") or name.endswith(".read_pickle"):
                found.append(name)
            elif isinstance(node.func, ast.Attribute) and ast.unparse(node.func.value) in PICKLE_MODULES:
                found.append(name)
    return found


def test_pickle_detector_catches_what_it_should():
    bad = ("import pickle\nfrom cloudpickle import loads\nnp.load(p)\nnumpy.load(p, allow_pickle=True)\n"
           "torch.load(f)\npd.read_pickle(f)\nx = np.load(p, allow_pickle=flag)\n")
    assert len(pickle_uses(bad)) == 7
    assert pickle_uses("# pickle is not used\n'''no pickle'''\nnp.load(p, allow_pickle=False)\n") == []


def test_package_never_unpickles():
    files = sorted(PACKAGE.rglob("*.py"))
    assert len(files) > 20
    hits = {str(f.relative_to(PACKAGE)): u for f in files if (u := pickle_uses(f.read_text(encoding="utf-8")))}
    assert hits == {}, hits
