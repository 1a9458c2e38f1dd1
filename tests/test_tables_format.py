"""ValueTable construction and the on-disk .npz format: round trip, checksum, refusals."""

import json
import zipfile

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from loganalytics import tables
from loganalytics.errors import InputError
from loganalytics.spec import ConceptSpec
from loganalytics.tables import format as fmt


def make_table(concept="wc-hj", shape=(5, 4, 3, 4, 3, 5), seed=0, **kw):
    axes = [np.linspace(-20, 20, shape[0]), np.linspace(-8, 8, shape[1]), np.linspace(-1.2, 1.2, shape[2]),
            np.linspace(0, 30, shape[3]), np.linspace(-1.2, 1.2, shape[4]), np.linspace(0, 30, shape[5])]
    values = np.random.default_rng(seed).normal(size=shape).astype(np.float32)
    return tables.ValueTable(concept, tuple(axes), values, ConceptSpec().to_dict(), **kw)


def test_round_trip_file_and_directory(tmp_path):
    t = make_table(params={"family": "linear", "alpha1": [1.0], "alpha2": [2.0]},
                   metadata={"n_steps": np.int64(40), "errors": (0.1, 0.2)}, concept="hocbf-hj")
    assert t.metadata == {"n_steps": 40, "errors": [0.1, 0.2]}  # normalized to JSON types
    out = tables.save(t, tmp_path / "tabs")
    assert out == tmp_path / "tabs" / "hocbf-hj.npz"
    for path in (out, tmp_path / "tabs"):
        back = tables.load(path)
        assert back == t and back.checksum == t.checksum
        np.testing.assert_array_equal(back.values, t.values)
        assert back.values.dtype == np.float32 and not back.values.flags.writeable
        assert back.spec == t.spec and back.params == t.params and back.metadata == t.metadata
        for a, b in zip(back.axes, t.axes, strict=True):
            np.testing.assert_array_equal(a, b)
    assert not list((tmp_path / "tabs").glob(".*"))  # no temp files left behind
    named = tables.save(t, tmp_path / "x.npz")
    assert named == tmp_path / "x.npz" and tables.load(named) == t
    (tmp_path / "file.txt").write_text("x")
    with pytest.raises(InputError, match="not a directory"):
        tables.save(t, tmp_path / "file.txt")


def test_npz_has_no_pickle_and_a_json_header(tmp_path):
    path = tables.save(make_table(), tmp_path)
    with np.load(path, allow_pickle=False) as npz:
        assert set(npz.files) == {"values", "header"}
        header = json.loads(npz["header"].tobytes())
    assert header["format"] == tables.FORMAT_NAME and header["format_version"] == tables.FORMAT_VERSION
    assert [a["name"] for a in header["axes"]] == list(tables.AXIS_NAMES)
    assert header["axes"][0] == {"name": "dx", "unit": "m", "lo": -20.0, "hi": 20.0, "n": 5}
    assert header["checksum"].startswith("sha256:") and header["values"]["shape"] == [5, 4, 3, 4, 3, 5]
    assert tables.read_header(path)["concept"] == "wc-hj"


def test_checksum_covers_values_and_metadata():
    t = make_table()
    v = t.values.copy()
    v[1, 2, 0, 3, 1, 4] = np.nextafter(v[1, 2, 0, 3, 1, 4], np.float32(np.inf))
    assert tables.ValueTable(t.concept, t.axes, v, t.spec).checksum != t.checksum
    assert make_table(metadata={"a": 1}).checksum != t.checksum
    assert make_table().checksum == t.checksum


def _rewrite(path, header=None, values=None):
    with np.load(path, allow_pickle=False) as npz:
        h = json.loads(npz["header"].tobytes()) if header is None else header
        vals = npz["values"] if values is None else values
    with open(path, "wb") as fh:
        np.savez_compressed(fh, values=vals, header=np.frombuffer(json.dumps(h).encode(), np.uint8))


def _header(path):
    with np.load(path, allow_pickle=False) as npz:
        return json.loads(npz["header"].tobytes())


@pytest.mark.parametrize("corrupt, message", [
    (lambda p: _rewrite(p, values=np.load(p)["values"] + np.float32(1e-3)), "checksum mismatch"),
    (lambda p: _rewrite(p, header={**_header(p), "metadata": {"edited": True}}), "checksum mismatch"),
    (lambda p: _rewrite(p, header={**_header(p), "format_version": tables.FORMAT_VERSION + 1}), "newer"),
    (lambda p: _rewrite(p, header={**_header(p), "format_version": "1"}), "unknown value-table format version"),
    (lambda p: _rewrite(p, header={**_header(p), "format": "other"}), "format is 'other'"),
    (lambda p: _rewrite(p, values=np.load(p)["values"].astype(np.float64)), "dtype float64"),
    (lambda p: _rewrite(p, values=np.load(p)["values"][:4]), "shape"),
    (lambda p: p.write_bytes(p.read_bytes()[: len(p.read_bytes()) // 2]), "not a readable .npz"),
    (lambda p: p.write_bytes(b""), "not a readable .npz"),
    (lambda p: p.write_text("hello"), "not a readable .npz"),
    (lambda p: np.savez(p, values=np.zeros(3)), "lacks 'header'/'values'"),
])
def test_bad_files_are_refused_with_one_line(tmp_path, corrupt, message):
    path = tables.save(make_table(), tmp_path / "t.npz")
    corrupt(path)
    with pytest.raises(InputError) as err:
        tables.load(path)
    assert message in str(err.value) and "t.npz" in str(err.value) and "\n" not in str(err.value)


def test_flipped_byte_inside_the_archive_is_refused(tmp_path):
    path = tables.save(make_table(), tmp_path / "t.npz")
    raw = bytearray(path.read_bytes())
    with zipfile.ZipFile(path) as z:
        info = z.getinfo("values.npy")
    name_len, extra_len = np.frombuffer(bytes(raw[info.header_offset + 26: info.header_offset + 30]), "<u2")
    start = info.header_offset + 30 + int(name_len) + int(extra_len)
    raw[start + info.compress_size // 2] ^= 0xFF  # inside the compressed payload
    path.write_bytes(bytes(raw))
    with pytest.raises(InputError, match="t.npz"):
        tables.load(path)


def test_directory_rules(tmp_path):
    with pytest.raises(InputError, match="no value table"):
        tables.load(tmp_path)
    with pytest.raises(InputError, match="no value table"):
        tables.load_dir(tmp_path)
    with pytest.raises(InputError, match="no such file"):
        tables.load(tmp_path / "missing.npz")
    with pytest.raises(InputError, match="no such directory"):
        tables.load_dir(tmp_path / "missing")
    tables.save(make_table("wc-hj"), tmp_path)
    tables.save(make_table("brake", seed=1), tmp_path)
    with pytest.raises(InputError, match="holds 2 value tables"):
        tables.load(tmp_path)
    assert sorted(tables.load_dir(tmp_path)) == ["brake", "wc-hj"]
    tables.save(make_table("brake", seed=2), tmp_path / "brake2.npz")
    with pytest.raises(InputError, match="also in"):
        tables.load_dir(tmp_path)


def test_default_dir(monkeypatch, tmp_path):
    monkeypatch.setenv("LOGANALYTICS_TABLES", str(tmp_path))
    assert tables.default_dir() == tmp_path
    monkeypatch.delenv("LOGANALYTICS_TABLES")
    assert tables.default_dir() == fmt.Path(fmt.__file__).resolve().parents[2] / "value_tables"
    assert (tables.default_dir().parent / "pyproject.toml").exists()


@pytest.mark.parametrize("kw, message", [
    ({"concept": "WC HJ"}, "concept"),
    ({"axes": (np.linspace(0, 1, 5),) * 5}, "6 axes"),
    ({"axes": (np.array([0.0, 1.0, 3.0]),) + (np.linspace(0, 1, 2),) * 5}, "uniformly spaced"),
    ({"axes": (np.array([1.0, 0.0]),) + (np.linspace(0, 1, 2),) * 5}, "strictly increasing"),
    ({"values": np.zeros((2,) * 5, np.float32)}, "shape"),
    ({"values": np.full((2,) * 6, np.nan, np.float32)}, "non-finite"),
    ({"metadata": {"x": float("nan")}}, "JSON"),
])
def test_invalid_tables_are_rejected(kw, message):
    args = {"concept": "wc-hj", "axes": (np.linspace(0, 1, 2),) * 6, "values": np.zeros((2,) * 6, np.float32),
            "spec": {}, **kw}
    with pytest.raises(ValueError, match=message):
        tables.ValueTable(**args)


def test_float32_axes_are_canonicalized():
    ax = tuple(np.linspace(0, 1, 7, dtype=np.float32) * 0.4 * np.pi for _ in range(6))
    t = tables.ValueTable("wc-hj", ax, np.zeros((7,) * 6, np.float32), {})
    assert all(a.dtype == np.float64 and np.allclose(a, b, atol=1e-6) for a, b in zip(t.axes, ax, strict=True))


json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-2**53, 2**53) | st.floats(allow_nan=False, allow_infinity=False)
    | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=6), inner, max_size=3),
    max_leaves=10,
)


@settings(max_examples=25, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(metadata=st.dictionaries(st.text(max_size=8), json_values, max_size=4))
def test_any_json_metadata_round_trips_with_its_checksum(tmp_path, metadata):
    t = make_table(shape=(2, 2, 2, 2, 2, 3), metadata=metadata)
    back = tables.load(tables.save(t, tmp_path / "m.npz"))
    assert back.metadata == t.metadata and back.checksum == t.checksum
