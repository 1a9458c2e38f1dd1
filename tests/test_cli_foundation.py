"""The CLI entry point and its error contract."""

import json
import subprocess
import sys

from loganalytics.cli import main


def run(*args):
    return subprocess.run([sys.executable, "-m", "loganalytics", *args], capture_output=True, text=True)


def test_help_lists_commands():
    out = run("--help")
    assert out.returncode == 0
    assert "spec" in out.stdout


def test_spec_prints_defaults(capsys):
    assert main(["spec"]) == 0
    spec = json.loads(capsys.readouterr().out)
    assert spec["ellipse"] == [5.4, 2.4] and spec["horizon"] == 2.0


def test_bad_spec_is_one_error_line(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text('{"wheelbase": -1}')
    out = run("spec", str(bad))
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:") and "bad.json" in lines[0]
    assert "Traceback" not in out.stderr


def test_version_flag(capsys):
    from loganalytics import __version__

    assert main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == __version__


def test_usage_errors_exit_2_with_click_usage_not_internal_error(capsys):
    # typer raises its vendored copies of click's exceptions; they are usage errors, not bugs
    assert main(["no-such-command"]) == 2
    assert main(["score"]) == 2
    err = capsys.readouterr().err
    assert "internal error" not in err and "Usage:" in err
