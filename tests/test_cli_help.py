"""``--help`` of every command shows every option's whole help text, its default, and flags as flags.

With typer's rich help, a help string containing ``[default: ...]`` lost that part (rich read
it as a markup tag: "Directory of value tables ."), and every flag was shown as ``<bool>``.
"""

from __future__ import annotations

import pytest
import typer

from loganalytics.cli import app, main


def _commands(group, path: tuple[str, ...] = ()):
    """(name path, command) of every command and group under ``group`` (typer's click objects)."""
    for name, command in sorted(group.commands.items()):
        yield (*path, name), command
        if hasattr(command, "commands"):
            yield from _commands(command, (*path, name))


COMMANDS = list(_commands(typer.main.get_command(app)))


def _flat(text: str) -> str:
    return "".join(text.split())  # the help is wrapped to the terminal: compare without whitespace


def test_every_command_is_checked():
    names = {" ".join(path) for path, _ in COMMANDS}
    assert {"score", "report", "predict", "bench", "spec", "learn hocbf", "learn cvae", "learn sweep"} <= names


@pytest.mark.parametrize("path,command", COMMANDS, ids=[" ".join(p) for p, _ in COMMANDS])
def test_help_shows_each_option_help_and_default(path, command, capsys):
    assert main([*path, "--help"]) == 0
    shown = capsys.readouterr().out
    flat = _flat(shown)
    assert "<bool>" not in shown, shown
    for param in command.params:
        if getattr(param, "hidden", False):
            continue
        if param.help:  # the whole text, brackets and all
            assert _flat(param.help) in flat, (param.name, param.help, shown)
        simple = isinstance(param.default, (str, int, float)) and not isinstance(param.default, bool)
        option = getattr(param, "param_type_name", "") == "option"
        if option and not param.is_flag and simple and param.show_default is not False:
            assert f"[default:{param.default}" in flat, (param.name, param.default, shown)


def test_score_has_a_progress_switch(tmp_path, capsys):
    from fuzz import corpus

    log, tables = corpus.frame_parquet(tmp_path), corpus.tables_dir(tmp_path)
    out = tmp_path / "s.parquet"
    assert main(["score", str(log), "--tables", str(tables), "--out", str(out), "--no-progress"]) == 0
    captured = capsys.readouterr()
    assert captured.err == "" and captured.out.startswith("scored ")
