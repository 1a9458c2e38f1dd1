"""Regression tests for the bad-input bugs the reliability fuzzing found (one test per bug).

Each reproduces the input that used to escape the ``error:`` contract (a raw exception, a
multi-line Rust panic on stderr, or a corrupted file that loaded as if it were fine).
"""

from __future__ import annotations

import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from fuzz import corpus
from loganalytics.errors import InputError


def _flips(data: bytes, n: int = 150):
    """``n`` single-byte flips (XOR 0xFF) spread evenly over ``data``."""
    for i in np.linspace(0, len(data) - 1, min(n, len(data))).astype(int):
        yield int(i), data[:i] + bytes([data[i] ^ 0xFF]) + data[i + 1:]


def _loads_or_input_error(load, path: Path, data: bytes) -> str:
    path.write_bytes(data)
    try:
        load(path)
    except InputError as exc:
        assert "\n" not in str(exc)
        return "error"
    return "ok"


def _import(path):
    from loganalytics import io

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return io.import_log(path)


def test_traffic_weaving_npz_corrupt_zip_member_is_input_error(tmp_path):
    """A flipped byte inside an NPZ member raised zipfile.BadZipFile (bad CRC-32) out of the reader."""
    data = corpus.tw_npz(tmp_path).read_bytes()
    outcomes = {_loads_or_input_error(_import, tmp_path / "case.npz", d) for _, d in _flips(data)}
    assert "error" in outcomes


def _set_encrypted_flag(data: bytes, *, central: bool, local: bool) -> bytes:
    """``data`` (a zip) with the general-purpose "encrypted" bit set in its headers."""
    buf = bytearray(data)
    for signature, flag_offset, wanted in ((b"PK\x03\x04", 6, local), (b"PK\x01\x02", 8, central)):
        start = 0
        while wanted and (start := buf.find(signature, start)) >= 0:
            buf[start + flag_offset] |= 0x1
            start += 4
    return bytes(buf)


@pytest.mark.parametrize("central,local", [(True, True), (True, False), (False, True)])
def test_traffic_weaving_npz_encrypted_member_is_input_error(tmp_path, central, local):
    """A zip member flagged encrypted raised zipfile's RuntimeError ("password required") out of the reader.

    Found by hypothesis 6.173's draw of a single flipped byte in the central directory.
    """
    data = _set_encrypted_flag(corpus.tw_npz(tmp_path).read_bytes(), central=central, local=local)
    path = tmp_path / "encrypted.npz"
    path.write_bytes(data)
    if central:
        with pytest.raises(InputError, match="encrypted"):
            _import(path)
    else:  # zipfile trusts the central directory: the local flag alone is not read; any outcome but a crash
        assert _loads_or_input_error(_import, path, data) in ("ok", "error")


def test_traffic_weaving_npz_oversized_member_is_refused_before_reading(tmp_path, monkeypatch):
    """A member whose declared expanded size exceeds the limit is refused from the central directory."""
    from loganalytics.io import traffic_weaving

    path = corpus.tw_npz(tmp_path)
    monkeypatch.setattr(traffic_weaving, "MAX_NPZ_MEMBER_BYTES", 64)
    with pytest.raises(InputError, match="declares"):
        _import(path)


def test_traffic_weaving_jld_corrupt_hdf5_is_input_error(tmp_path):
    """A flipped byte in the HDF5 structure raised h5py's RuntimeError/KeyError out of the reader."""
    data = corpus.tw_jld(tmp_path).read_bytes()
    outcomes = {_loads_or_input_error(_import, tmp_path / "case.jld", d) for _, d in _flips(data, 250)}
    assert "error" in outcomes


@pytest.mark.parametrize("token", ["inf", "-inf", "1e309", "Infinity"])
def test_traffic_weaving_csv_infinite_field_names_line_and_column(tmp_path, token):
    """An infinite number in the CSV (only NaN was checked) produced a frame with speed = inf."""
    lines = corpus.tw_csv(tmp_path).read_text().splitlines()
    cells = lines[5].split(",")
    cells[5] = token  # xd1
    lines[5] = ",".join(cells)
    path = tmp_path / "bad.csv"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError) as info:
        _import(path)
    assert info.value.line == 6 and info.value.column == 6 and "xd1" in info.value.message


def test_value_table_corrupt_deflate_stream_is_input_error(tmp_path):
    """A flipped byte in a compressed member raised zlib.error out of tables.load."""
    from loganalytics import tables

    original = corpus.table_file(tmp_path)
    want = tables.load(original).checksum
    outcomes = []
    for _, d in _flips(original.read_bytes(), 400):
        outcomes.append(_loads_or_input_error(tables.load, tmp_path / "case.npz", d))
        if outcomes[-1] == "ok":  # a flip in zip bookkeeping the reader does not use: same table
            assert tables.load(tmp_path / "case.npz").checksum == want
    assert outcomes.count("error") > len(outcomes) // 2


def test_frame_parquet_corruption_prints_no_rust_panic(tmp_path):
    """pl.read_parquet panicked on some corrupt pages; the panic hook wrote a multi-line backtrace
    to stderr before the exception became an InputError, breaking the one-line contract."""
    data = corpus.frame_parquet(tmp_path).read_bytes()
    case, out = tmp_path / "case.parquet", tmp_path / "out.parquet"
    for i in (86, len(data) // 2, 3784 % len(data)):
        case.write_bytes(data[:i] + bytes([data[i] ^ 0xFF]) + data[i + 1:])
        out.unlink(missing_ok=True)
        r = subprocess.run([sys.executable, "-m", "loganalytics", "import", str(case), "--out", str(out)],
                           capture_output=True, text=True, timeout=120)
        assert r.returncode in (0, 2), r.stderr
        if r.returncode == 2:
            assert len(r.stderr.strip().splitlines()) == 1 and "panicked" not in r.stderr, r.stderr
            assert not out.exists()


def test_scored_footer_column_swap_is_refused(tmp_path):
    """Swapping two column-chunk records in the (unchecksummed) parquet footer made read_scored
    return theta_a's values under v_a and vice versa, with every page CRC still valid."""
    from loganalytics import score

    path = corpus.scored_parquet(tmp_path)
    data = path.read_bytes()
    a, b = data.find(b"\x07theta_a\x15"), data.find(b"\x03v_a\x15")
    assert 0 < a < b
    # each record runs from its name to the next newline-free boundary: swap the two whole records
    start_a, start_b = data.rfind(b"\x19\x18", 0, a), data.rfind(b"\x19\x18", 0, b)
    end_a, end_b = start_b, data.find(b"\x19\x18", b + 4)
    rec_a, rec_b = data[start_a:end_a], data[start_b:end_b]
    swapped = data[:start_a] + rec_b + rec_a + data[end_b:]
    case = tmp_path / "case.parquet"
    case.write_bytes(swapped)
    try:
        frame, _ = score.read_scored(case)
    except InputError:
        return
    original, _ = score.read_scored(path)
    assert frame.equals(original), "a footer-corrupted scored file loaded with different rows"


@pytest.mark.parametrize("edit", ["config", "normalizer"])
def test_cvae_json_edits_are_refused(tmp_path, edit):
    """cvae.json config values were not type-checked ('hidden': inf reached flax and raised
    TypeError), and its checksum covered only the msgpack, so an edited normalizer loaded."""
    import json

    from loganalytics.learn import cvae

    model = corpus.cvae_dir(tmp_path)
    meta = json.loads((model / "cvae.json").read_text())
    if edit == "config":
        meta["config"]["hidden"] = float("inf")
    else:
        meta["normalizer"]["x_mean"][0] += 1.0
    (model / "cvae.json").write_text(json.dumps(meta))
    with pytest.raises(InputError, match="checksum"):
        cvae.load(model)


def test_cvae_config_values_are_type_checked():
    from loganalytics.learn import cvae

    for bad in ({"hidden": float("inf")}, {"latent": 0}, {"history": True}, {"features": []}):
        with pytest.raises(ValueError, match="CVAE config"):
            cvae.CVAEConfig.from_dict(bad)


def test_ctrl_c_inside_a_command_prints_one_line_and_exits_130(tmp_path, capfd, monkeypatch):
    """typer turns KeyboardInterrupt into a silent Exit(130); main() returned 130 with no message."""
    from loganalytics import score
    from loganalytics.cli import main

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(score, "write_scored", interrupted)
    log = corpus.frame_parquet(tmp_path)
    code = main(["score", str(log), "--tables", str(corpus.tables_dir(tmp_path)), "--out", str(tmp_path / "s.parquet")])
    err = capfd.readouterr().err.strip().splitlines()
    assert code == 130 and len(err) == 1 and err[0].startswith("error: ") and "interrupted" in err[0], err


def test_ctrl_c_during_start_up_imports_is_one_line():
    """SIGINT while ``python -m loganalytics`` was still importing printed a KeyboardInterrupt traceback."""
    import signal
    import time

    for delay in (0.3, 0.6):  # earlier, the signal lands in Python's own start-up (site import): not ours
        proc = subprocess.Popen([sys.executable, "-m", "loganalytics", "--help"], stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
        time.sleep(delay)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=120)
        if proc.returncode == 0 or (proc.returncode != 130 and "loganalytics" not in err):
            continue  # finished before the signal, or interrupted Python's start-up before any loganalytics code
        assert proc.returncode == 130 and "Traceback" not in err and len(err.strip().splitlines()) == 1, \
            (proc.returncode, err)


def test_scoring_a_traffic_weaving_log_does_not_crash_on_its_site(tmp_path, capfd):
    """The traffic-weaving importer records site 'traffic-weaving (VTD simulator)'; the scorer passed
    it to the NGSIM lane-adjacency lookup, which raised ValueError (exit 1, 'internal error')."""
    from loganalytics import score
    from loganalytics.cli import main

    out = tmp_path / "s.parquet"
    code = main(["score", str(corpus.tw_csv(tmp_path)), "--tables", str(corpus.tables_dir(tmp_path)), "--out",
                 str(out)])
    assert code == 0, capfd.readouterr().err
    frame, _ = score.read_scored(out)
    assert frame.height > 0 and frame["lane_relation"].is_not_null().any()


@pytest.mark.parametrize("case", ["swallowed", "stuck"])
def test_ctrl_c_cannot_be_lost(case):
    """SIGINT during a JAX compile landed in JAX's gc callback ("Exception ignored ... KeyboardInterrupt")
    and `tables build` ran on; after an interrupted XLA call the interpreter teardown segfaulted
    (status -11). Now a swallowed interrupt or a process that does not unwind in time ends with
    the one line and 130."""
    import signal

    body = {
        "swallowed": "class A:\n    def __del__(self):\n        raise KeyboardInterrupt\n"
                     "with interruptible():\n    A()\n    time.sleep(30)\n",
        "stuck": "with interruptible(grace=1.0):\n    signal.raise_signal(signal.SIGINT) if False else None\n"
                 "    while True:\n        try:\n            time.sleep(30)\n        except KeyboardInterrupt:\n"
                 "            pass  # native code that cannot unwind\n",
    }[case]
    code = "import signal, time\nfrom loganalytics.interrupt import interruptible\n" + body
    proc = subprocess.Popen([sys.executable, "-c", code], stderr=subprocess.PIPE, text=True)
    if case == "stuck":
        import time

        time.sleep(2.0)
        proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert err.strip().splitlines() == ["error: interrupted; no partial output was written"], err


def test_scored_footer_with_undecodable_column_name_is_input_error(tmp_path):
    """A flipped byte inside a column name in the footer raised UnicodeDecodeError out of read_scored."""
    from loganalytics import score

    data = corpus.scored_parquet(tmp_path).read_bytes()
    at = data.rfind(b"theta_a") + 2
    case = tmp_path / "case.parquet"
    case.write_bytes(data[:at] + b"\xa6" + data[at + 1:])
    with pytest.raises(InputError):
        score.read_scored(case)


def test_traffic_weaving_absurd_speed_is_refused(tmp_path):
    """The traffic-weaving readers did not apply the frame contract: xd = 1e40 gave speed 1e40 m/s."""
    lines = corpus.tw_csv(tmp_path).read_text().splitlines()
    cells = lines[3].split(",")
    cells[5] = "9" * 40  # xd1
    lines[3] = ",".join(cells)
    path = tmp_path / "absurd.csv"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError, match="speed"):
        _import(path)


def test_scored_footer_check_cannot_abort_the_process(tmp_path):
    """The footer column-map check (3dc0b2b) touched column-chunk records before pyarrow had read
    them; on a corrupt record pyarrow threw an untranslated C++ exception: 'Fatal Python error: Aborted'."""
    code = (
        "import sys; sys.path.insert(0, 'tests')\n"
        "from pathlib import Path\n"
        "from fuzz import corpus\n"
        "from fuzz.mutations import apply\n"
        "from loganalytics import score\n"
        "from loganalytics.errors import InputError\n"
        f"root = Path({str(tmp_path)!r})\n"
        "data = corpus.scored_parquet(root).read_bytes()\n"
        "bad = apply(data, [('drop', 0.21457726706149077, 168, b''), ('flip', 0.3956110045294431, 15, b''),"
        " ('flip', 0.09888289223717919, 136, b'')])\n"
        "(root / 'case.parquet').write_bytes(bad)\n"
        "try:\n    score.read_scored(root / 'case.parquet')\nexcept InputError:\n    print('refused')\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                          cwd=Path(__file__).resolve().parents[1])
    assert proc.returncode == 0 and "Aborted" not in proc.stderr, proc.stderr[-2000:]


def test_invalid_utf8_in_parquet_schema_metadata_is_input_error(tmp_path, capfd):
    """A corrupted byte in the footer's schema metadata made pl.from_arrow panic on invalid UTF-8
    (PanicException and a Rust backtrace on stderr) after every page CRC had verified."""
    from fuzz.mutations import apply
    from loganalytics import score

    data = corpus.scored_parquet(tmp_path).read_bytes()
    case = tmp_path / "case.parquet"
    case.write_bytes(apply(data, [("insert", 0.20380689612712516, 242, b""), ("insert", 0.20380689612712516, 242, b""),
                                  ("flip", 0.7877677284094058, 147, b"")]))
    try:
        score.read_scored(case)
    except InputError:
        pass
    assert "panicked" not in capfd.readouterr().err


# -- issue 14: what a hostile or unlucky input still got through ---------------------------------
def _same_package(cwd: Path) -> dict:
    """subprocess.run arguments that make a child Python import the loganalytics under test."""
    import os

    import loganalytics

    root = str(Path(loganalytics.__file__).resolve().parents[1])
    return {"cwd": cwd, "env": {**os.environ, "PYTHONPATH": os.pathsep.join([root, os.environ.get("PYTHONPATH", "")])}}


def _tw_jld(tmp_path: Path, car1, name: str = "trial.jld") -> Path:
    """A traffic-weaving JLD whose ``car1`` is made by ``car1(h5, states)``; car2 a plain dataset."""
    import h5py

    states = corpus._tw_states().T[:, :, None].astype(np.float32)  # (6, T, 1)
    path = tmp_path / name
    with h5py.File(path, "w", userblock_size=512) as h5:
        car1(h5, states)
        h5["car2"] = states - np.array([12.0, 4.3, 0, 0, 0, 0], np.float32)[:, None, None]
    with open(path, "r+b") as fh:
        fh.write(b"Julia data file (HDF5), version 0.1.1")
    return path


def _other_hdf5(tmp_path: Path, states) -> Path:
    import h5py

    with h5py.File(tmp_path / "elsewhere.h5", "w") as other:
        other["data"] = states
    return tmp_path / "elsewhere.h5"


def _external_link(tmp_path):
    import h5py

    return lambda h5, s: h5.__setitem__("car1", h5py.ExternalLink(str(_other_hdf5(tmp_path, s)), "/data"))


def _virtual(tmp_path):
    import h5py

    def make(h5, s):
        layout = h5py.VirtualLayout(shape=s.shape, dtype=s.dtype)
        layout[:] = h5py.VirtualSource(str(_other_hdf5(tmp_path, s)), "data", shape=s.shape)
        h5.create_virtual_dataset("car1", layout)

    return make


def _external_storage(tmp_path):
    def make(h5, s):
        raw = tmp_path / "elsewhere.bin"
        raw.write_bytes(s.astype("<f4").tobytes())
        h5.create_dataset("car1", shape=s.shape, dtype="<f4", external=[(str(raw), 0, s.nbytes)])

    return make


def _soft_link(tmp_path):
    import h5py

    def make(h5, s):
        h5["data"] = s
        h5["car1"] = h5py.SoftLink("/data")

    return make


def _group(tmp_path):
    return lambda h5, s: h5.create_group("car1")


@pytest.mark.parametrize("make,match", [(_external_link, "ExternalLink"), (_virtual, "virtual"),
                                        (_external_storage, "external file"), (_soft_link, "SoftLink"),
                                        (_group, "Group")])
def test_jld_reads_only_datasets_stored_in_the_file(tmp_path, make, match):
    """Issue 14: a car1 that was an external link, a virtual dataset or raw storage in another file
    imported with exit 0 and that other file's bytes as trajectories; soft links and groups where a
    dataset belongs are refused too."""
    path = _tw_jld(tmp_path, make(tmp_path))
    with pytest.raises(InputError, match=match):
        _import(path)


def test_jld_refuses_declared_shapes_before_reading(tmp_path, monkeypatch):
    """Issue 14: a 9 KB .jld declaring car1 of shape (7, 1e8, 1) was read (2.7 GB) before its shape
    was checked. Now the declared shape is refused and the dataset is never read."""
    import h5py

    from loganalytics.io import traffic_weaving

    def read_called(self, *args, **kwargs):
        raise AssertionError(f"dataset {self.name} of shape {self.shape} was read")

    for shape in ((7, 100_000_000, 1), (6, getattr(traffic_weaving, "MAX_JLD_STEPS", 10**6) + 1, 1)):
        path = _tw_jld(tmp_path, lambda h5, s, shape=shape: h5.create_dataset("car1", shape=shape, dtype="f4",
                                                                               chunks=(1, 4096, 1)),
                       name=f"declared{shape[0]}.jld")
        assert path.stat().st_size < 64 << 10
        with monkeypatch.context() as patch:
            patch.setattr(h5py.Dataset, "__getitem__", read_called)
            with pytest.raises(InputError, match="has shape"):
                _import(path)


def test_jld_real_trials_still_load():
    from loganalytics.io import traffic_weaving

    trials = traffic_weaving.read_jld_dir(corpus.ROOT / "examples" / "data" / "traffic_weaving" / "HITL_samples")
    assert len(trials) == 5 and all(len(t.car1) >= 50 for t in trials)


def _rewrite_mcap(src: Path, dst: Path, *, schema: dict | None = None, crcs: bool = True, edit=None) -> Path:
    """``src``'s /agents messages and metadata written again to ``dst`` with another stored schema,
    without CRCs, or with each message's JSON passed through ``edit(doc) -> doc``."""
    import json

    from mcap.reader import make_reader
    from mcap.writer import CompressionType, Writer

    with open(src, "rb") as fh:
        reader = make_reader(fh)
        messages = [(s, m) for s, _, m in reader.iter_messages(topics=["/agents"])]
        metadata = [(r.name, r.metadata) for r in reader.iter_metadata()]
    stored = messages[0][0]
    with open(dst, "wb") as fh:
        writer = Writer(fh, compression=CompressionType.ZSTD, enable_crcs=crcs, enable_data_crcs=crcs)
        writer.start(profile="", library="test")
        sid = writer.register_schema(stored.name, stored.encoding,
                                     json.dumps(schema).encode() if schema else stored.data)
        cid = writer.register_channel("/agents", "json", sid)
        for _, m in messages:
            data = m.data if edit is None else json.dumps(edit(json.loads(m.data))).encode()
            writer.add_message(cid, log_time=m.log_time, publish_time=m.publish_time, data=data, sequence=m.sequence)
        for name, values in metadata:
            writer.add_metadata(name, values)
        writer.finish()
    return dst


def test_mcap_stored_schema_is_never_fetched_from(tmp_path):
    """Issue 14: the jsonschema stored in the MCAP was trusted; a remote ``$ref`` made the import send
    an HTTP request. Messages are checked against the project's own layout: nothing is fetched."""
    import http.server
    import threading

    requests = []

    class Handler(http.server.BaseHTTPRequestHandler):
        def do_GET(self):
            requests.append(self.path)
            self.send_response(200)
            self.send_header("Content-Type", "application/json")
            self.end_headers()
            self.wfile.write(b"{}")

        def log_message(self, *args):
            pass

    server = http.server.HTTPServer(("127.0.0.1", 0), Handler)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    try:
        url = f"http://127.0.0.1:{server.server_address[1]}/schema.json"
        path = _rewrite_mcap(corpus.mcap(tmp_path), tmp_path / "ref.mcap",
                             schema={"title": "loganalytics.AgentFrame", "$ref": url})
        log = _import(path)
    finally:
        server.shutdown()
    assert requests == [] and log.frame.height > 0


def test_mcap_stored_schema_pattern_cannot_hang_the_import(tmp_path):
    """Issue 14: a stored schema with ``pattern: ^(a+)+$`` hung the import for over 120 s
    (catastrophic backtracking on a log_id of a's and one other character)."""
    evil = "a" * 34 + "!"
    src = corpus.mcap(tmp_path)
    path = _rewrite_mcap(src, tmp_path / "redos.mcap", edit=lambda doc: {**doc, "log_id": evil},
                         schema={"title": "loganalytics.AgentFrame", "type": "object",
                                 "properties": {"log_id": {"type": "string", "pattern": "^(a+)+$"}}})
    code = ("import sys, warnings; warnings.simplefilter('ignore')\n"
            "from loganalytics import io\n"
            f"log = io.import_log({str(path)!r}); print(log.frame['log_id'][0])\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=False,
                          **_same_package(tmp_path))
    assert proc.returncode == 0 and proc.stdout.strip() == evil, proc.stderr[-2000:]


def test_mcap_byte_flips_never_change_what_loads(tmp_path):
    """Issue 14: MCAP was read without CRC checks: 57 of 300 single-byte flips imported with exit 0
    and changed values. Chunk and data-section CRCs are verified: a flip is refused, or (in the
    summary section, which is not used) loads exactly the original."""
    from loganalytics import io

    path = corpus.mcap(tmp_path)
    original = io.import_log(path).frame
    outcomes = []
    for _, data in _flips(path.read_bytes(), 300):
        case = tmp_path / "case.mcap"
        outcomes.append(_loads_or_input_error(_import, case, data))
        if outcomes[-1] == "ok":
            assert _import(case).frame.equals(original), "a corrupted MCAP loaded with different values"
    assert outcomes.count("error") > 100


def test_mcap_without_crcs_loads_with_a_warning(tmp_path, capfd):
    from loganalytics.cli import main

    path = _rewrite_mcap(corpus.mcap(tmp_path), tmp_path / "nocrc.mcap", crcs=False)
    assert main(["import", str(path), "--out", str(tmp_path / "out.parquet")]) == 0
    err = capfd.readouterr().err.splitlines()
    assert any(line.startswith("warning: ") and "CRC" in line for line in err), err


@pytest.mark.parametrize("dropped", [("preceding_vel",), ("preceding_local_y", "preceding_acc")])
def test_tidy_without_leader_columns_names_the_leaders_it_leaves_out(tmp_path, capfd, dropped):
    """Issue 14: dropping the leader columns from a tidy NGSIM file imported 64 of 93 vehicles with 0
    warnings. Every vehicle left out is named in a warning line and counted in the metadata."""
    import re

    import polars as pl

    from loganalytics import io
    from loganalytics.cli import main

    full = io.import_log(corpus.TIDY)
    cut = tmp_path / "no_leaders.csv"
    pl.read_csv(corpus.TIDY, infer_schema_length=0).drop(dropped).write_csv(cut)
    out = tmp_path / "out.parquet"
    assert main(["import", str(cut), "--out", str(out)]) == 0
    warned = [line for line in capfd.readouterr().err.splitlines() if line.startswith("warning: ")]
    named = {int(v) for line in warned for v in re.findall(r"\b\d+\b", line.split("not imported:", 1)[-1])} \
        if any("not imported:" in line for line in warned) else set()
    kept = set(io.import_log(out).frame["agent_id"].unique().to_list())
    lost = set(full.frame["agent_id"].unique().to_list()) - kept
    assert len(lost) == 29 and lost <= named, (sorted(lost - named), warned)
    meta = io.import_log(cut).meta
    assert meta["warnings"]["leaders_not_imported"] == 29 and sorted(lost) == meta["leaders_not_imported"]



def test_tidy_with_leader_values_but_no_leader_ids_is_refused(tmp_path):
    """Found by the line-by-line fuzz check: a damaged ``preceding`` header name left the leader values
    without their ids, so the leaders vanished with a warning that could not name them."""
    import polars as pl

    cut = tmp_path / "no_ids.csv"
    pl.read_csv(corpus.TIDY, infer_schema_length=0).drop("preceding").write_csv(cut)
    with pytest.raises(InputError, match="no 'preceding' column"):
        _import(cut)

def _edited_tidy(tmp_path: Path, edit) -> tuple[Path, int, int]:
    """The first 30 frames of the real tidy excerpt with ``edit(table, vehicle, frame)`` applied to a
    follower row in the middle of one vehicle's track; returns (path, vehicle, frame)."""
    import polars as pl

    table = pl.read_csv(corpus.tidy(tmp_path, frames=30), infer_schema_length=0)
    counts = table.group_by("vehicle_id").len().filter(pl.col("len") >= 20).sort("vehicle_id")
    vehicle = counts["vehicle_id"][0]
    frames = sorted(int(f) for f in table.filter(pl.col("vehicle_id") == vehicle)["frame_id"])
    frame = frames[len(frames) // 2]
    path = tmp_path / "edited.csv"
    edit(table, vehicle, str(frame)).write_csv(path)
    return path, int(vehicle), frame


def _set(column: str, value, *, from_frame: bool = False):
    import polars as pl

    def edit(table, vehicle, frame):
        rows = (pl.col("vehicle_id") == vehicle) & ((pl.col("frame_id").cast(pl.Int64) >= int(frame)) if from_frame
                                                    else (pl.col("frame_id") == frame))
        new = value(pl.col(column).cast(pl.Float64)) if callable(value) else pl.lit(str(value))
        return table.with_columns(pl.when(rows).then(new.cast(pl.String)).otherwise(pl.col(column)).alias(column))

    return edit


@pytest.mark.parametrize("kind,edit", [
    ("implausible_steps", _set("local_y", lambda y: y + 1000.0)),            # a 1,000 m jump at normal speed
    ("dimension_changes", _set("v_length", lambda v: v * 3, from_frame=True)),  # the vehicle's length triples
    ("unknown_lanes", _set("lane_id", 99)),                                  # lane 99 on I-80
])
def test_impossible_motion_is_warned_with_vehicle_and_frame(tmp_path, capfd, kind, edit):
    """Issue 14: physically impossible motion imported with 0 warnings. Now one ``warning:`` line names
    the vehicle and frame, and the count is in the metadata."""
    from loganalytics.cli import main
    from loganalytics.io.frame import parquet_meta

    path, vehicle, frame = _edited_tidy(tmp_path, edit)
    out = tmp_path / "out.parquet"
    assert main(["import", str(path), "--out", str(out)]) == 0
    warned = [line for line in capfd.readouterr().err.splitlines() if line.startswith("warning: ")]
    assert any(f"vehicle {vehicle} frame {frame}" in line or f"vehicle {vehicle} frame {frame - 1}->{frame}" in line
               for line in warned), warned
    assert parquet_meta(out)["warnings"][kind] >= 1


def test_impossible_values_are_errors_naming_vehicle_and_frame(tmp_path, capfd):
    """Issue 14: x = 1e12 m and time running backwards within a vehicle imported silently."""
    import polars as pl

    from loganalytics import io
    from loganalytics.cli import main

    path, _, _ = _edited_tidy(tmp_path, _set("local_y", 1e12))
    assert main(["import", str(path), "--out", str(tmp_path / "a.parquet")]) == 2
    err = capfd.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not a road coordinate" in err[0], err

    log = io.import_log(corpus.tidy(tmp_path, frames=30))
    agent = int(log.frame["agent_id"][0])
    second = int(log.frame.filter(pl.col("agent_id") == agent)["frame"][1])
    is_row = (pl.col("agent_id") == agent) & (pl.col("frame") == second)
    far = log.frame.with_columns(pl.when(is_row).then(1e12).otherwise(pl.col("x")).alias("x"))
    backwards = log.frame.with_columns(pl.when(is_row).then(-1.0).otherwise(pl.col("t")).alias("t"))
    for frame_, what in ((far, "not a road coordinate"), (backwards, "time must increase")):
        for suffix in (".parquet", ".mcap"):
            case = io.write_frame(frame_, log.meta, tmp_path / f"case{suffix}")
            assert main(["import", str(case), "--out", str(tmp_path / "b.parquet")]) == 2
            err = capfd.readouterr().err.strip().splitlines()
            assert len(err) == 1, err
            assert what in err[0] and f"vehicle {agent} " in err[0] and f"frame {second}" in err[0], err
