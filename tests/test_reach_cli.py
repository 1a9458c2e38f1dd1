"""``loganalytics tables build``: a tiny build loads back; bad options are one error line, no output."""

import json

import numpy as np
import pytest

from loganalytics import reach, tables
from loganalytics.cli import main


def test_build_writes_a_loadable_table(tmp_path, capsys):
    out = tmp_path / "t"
    assert main(["tables", "build", "--concept", "constant", "--grid", "5,5,3,3,3,3", "--horizon", "0.2",
                 "--no-progress", "--out", str(out)]) == 0
    table = tables.load(out)
    assert table.concept == "constant" and table.shape == (5, 5, 3, 3, 3, 3)
    assert table.spec["horizon"] == 0.2
    assert table.metadata["accuracy"] == "high" and table.metadata["method"] == "hj"
    assert "closed_form_check" in table.metadata
    assert "wrote" in capsys.readouterr().out


def test_closed_form_build_equals_closed_form(tmp_path):
    assert main(["tables", "build", "--concept", "brake", "--method", "closed-form", "--grid", "5,5,3,3,3,3",
                 "--out", str(tmp_path)]) == 0
    table = tables.load(tmp_path / "brake.npz")
    assert table.chart == "relative"
    mesh = np.stack(np.meshgrid(*table.axes, indexing="ij"), -1).reshape(-1, 6)
    mesh[:, 5] += mesh[:, 3]  # the stored last axis is dv = v_b - v_a
    np.testing.assert_allclose(table.values.reshape(-1), reach.closed_form_value("brake", mesh, table.spec), atol=1e-6)


@pytest.mark.parametrize(
    "args, message",
    [
        (["--concept", "nope"], "--concept"),
        (["--concept", "wc-hj", "--grid", "3,3"], "--grid"),
        (["--concept", "wc-hj", "--grid", "huge"], "--grid"),
        (["--concept", "wc-hj", "--accuracy", "ultra"], "--accuracy"),
        (["--concept", "wc-hj", "--method", "closed-form"], "closed-form"),
        (["--concept", "wc-hj", "--horizon", "-1"], "--horizon"),
    ],
)
def test_bad_options_fail_cleanly(tmp_path, capsys, args, message):
    out = tmp_path / "o"
    assert main(["tables", "build", *args, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error:") and message in err[0]
    assert not out.exists()


def test_bad_params_file_is_an_input_error(tmp_path, capsys):
    bad = tmp_path / "p.json"
    bad.write_text(json.dumps({"family": "linear", "alpha1": [-1.0], "alpha2": [1.0]}))
    out = tmp_path / "o"
    assert main(["tables", "build", "--concept", "hocbf-hj", "--params", str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "p.json" in err[0] and "positive" in err[0]
    assert not out.exists()
