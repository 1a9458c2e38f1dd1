"""``loganalytics tables info`` and ``loganalytics confusion`` through the CLI entry point."""

import numpy as np
import polars as pl

from loganalytics import tables
from loganalytics.cli import main

AXES = (np.linspace(-20, 20, 5), np.linspace(-8, 8, 3), np.linspace(-1.2, 1.2, 3), np.linspace(15, 30, 4),
        np.linspace(-1.2, 1.2, 3), np.linspace(15, 30, 4))
SHAPE = tuple(a.size for a in AXES)


def write_tables(directory):
    dx = AXES[0].reshape(-1, 1, 1, 1, 1, 1) * np.ones(SHAPE)
    specs = {"wc-hj": np.abs(dx) - 10, "brake": np.abs(dx) - 15}  # unsafe at 1 (WC) / 3 (Brake) of 5 dx
    for concept, values in specs.items():
        tables.save(tables.ValueTable(concept, AXES, values.astype(np.float32), {"horizon": 2.0},
                                      metadata={"grid_preset": "test"}), directory)


def test_info_on_a_file_and_a_directory(tmp_path, capsys):
    write_tables(tmp_path)
    assert main(["tables", "info", str(tmp_path / "wc-hj.npz")]) == 0
    out = capsys.readouterr().out
    t = tables.load(tmp_path / "wc-hj.npz")
    for text in ("concept:  wc-hj", t.checksum, "5x3x3x4x3x4", "theta_a", "rad", "m/s", "horizon: 2.0",
                 "grid_preset: \"test\"", "params: none", " B on disk)"):
        assert text in out, text
    assert main(["tables", "info", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "2 value tables" in out and "concept:  brake" in out and "concept:  wc-hj" in out


def test_info_errors_are_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"PK\x03\x04 truncated")
    assert main(["tables", "info", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error:") and "bad.npz" in err[0]
    assert main(["tables", "info", str(tmp_path / "empty")]) == 2


def test_confusion_writes_csv(tmp_path, capsys):
    write_tables(tmp_path / "tabs")
    out = tmp_path / "c.csv"
    assert main(["confusion", "--tables", str(tmp_path / "tabs"), "--out", str(out)]) == 0
    frame = pl.read_csv(out)
    assert frame.columns[:5] == ["concept", "ref_safe_safe", "ref_safe_unsafe", "ref_unsafe_safe", "ref_unsafe_unsafe"]
    assert frame["concept"].to_list() == ["wc-hj", "brake"]
    brake = frame.row(1, named=True)
    assert [brake[c] for c in frame.columns[1:5]] == [40.0, 40.0, 0.0, 20.0]
    assert "brake" in capsys.readouterr().out


def test_confusion_default_dir_and_missing_reference(tmp_path, monkeypatch, capsys):
    write_tables(tmp_path)
    (tmp_path / "wc-hj.npz").unlink()
    monkeypatch.setenv("LOGANALYTICS_TABLES", str(tmp_path))
    out = tmp_path / "c.csv"
    assert main(["confusion", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no 'wc-hj' table" in err[0] and str(tmp_path) in err[0]
    assert not out.exists()


def test_tables_app_is_importable_for_other_command_modules():
    from loganalytics.cli.tables import tables_app

    assert "info" in {c.name or c.callback.__name__ for c in tables_app.registered_commands}
