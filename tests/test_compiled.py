"""compiled.cold_kernels: a cached kernel is cold until its first call has saved it, warm after."""

from __future__ import annotations

import subprocess
import sys
import textwrap


def test_a_cached_kernel_is_cold_until_called(tmp_path):
    (tmp_path / "kern.py").write_text(textwrap.dedent("""
        import numba

        @numba.njit(cache=True)
        def twice(x):
            return 2 * x

        @numba.njit  # not cached on disk: never reported
        def thrice(x):
            return 3 * x
        """))
    probe = ("import sys, kern; from loganalytics.compiled import cold_kernels; "
             "print(cold_kernels(['kern'])); kern.twice(1.0); print(cold_kernels(['kern']))")
    env_path = f"{tmp_path}:{':'.join(sys.path)}"
    first = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True,
                           env={"PYTHONPATH": env_path, "NUMBA_CACHE_DIR": str(tmp_path / "cache")})
    assert first.stdout.split("\n")[:2] == ["['kern.twice']", "[]"], first
    again = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True,
                           env={"PYTHONPATH": env_path, "NUMBA_CACHE_DIR": str(tmp_path / "cache")})
    assert again.stdout.split("\n")[:2] == ["[]", "[]"], again


def _import_on_a_terminal(tmp_path, cache):
    """``loganalytics import`` of a small NGSIM file with stderr on a pseudo-terminal; returns that stderr."""
    import os
    import pty

    from io_fixtures import tidy_subset  # the first 60 frames of the real NGSIM excerpt

    src = tmp_path / "tidy_small.csv"
    if not src.exists():
        tidy_subset(tmp_path)
    master, slave = pty.openpty()
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache), "PYTHONPATH": os.pathsep.join(sys.path)}
    proc = subprocess.Popen([sys.executable, "-m", "loganalytics", "import", str(src), "--out",
                             str(tmp_path / "out.parquet")], stdout=subprocess.PIPE, stderr=slave, env=env)
    os.close(slave)
    chunks = []
    while True:
        try:
            data = os.read(master, 4096)
        except OSError:  # EIO: the child closed the terminal
            break
        if not data:
            break
        chunks.append(data)
    os.close(master)
    proc.communicate(timeout=300)
    assert proc.returncode == 0, b"".join(chunks)
    return b"".join(chunks).decode(errors="replace")


def test_import_says_so_on_a_terminal_when_it_compiles_then_not_again(tmp_path):
    notice = "note: compiling kernels (first run only, about 10 s)"
    cache = tmp_path / "cache"  # an empty numba cache: the first import compiles
    assert _import_on_a_terminal(tmp_path, cache).count(notice) == 1
    assert _import_on_a_terminal(tmp_path, cache).count(notice) == 0  # warm


def test_import_passes_its_progress_switch(tmp_path, monkeypatch, capfd):
    from io_fixtures import tidy_subset
    from loganalytics import compiled
    from loganalytics.cli import main

    monkeypatch.setattr(compiled, "cold_kernels", lambda modules: list(modules))  # pretend every kernel is cold
    monkeypatch.setattr(compiled, "_stderr_is_terminal", lambda: True)
    src = tidy_subset(tmp_path)
    assert main(["import", str(src), "--out", str(tmp_path / "a.parquet"), "--no-progress"]) == 0
    assert "note:" not in capfd.readouterr().err
    assert main(["import", str(src), "--out", str(tmp_path / "b.parquet")]) == 0
    assert capfd.readouterr().err.count("note: compiling kernels") == 1


def test_no_notice_on_piped_stderr(tmp_path, monkeypatch, capfd):
    from loganalytics import compiled

    monkeypatch.setattr(compiled, "cold_kernels", lambda modules: ["m.k"])
    assert compiled.notice_if_cold((["m"], 20)) is False  # captured stderr is no terminal
    monkeypatch.setattr(compiled, "_stderr_is_terminal", lambda: True)
    assert compiled.notice_if_cold((["m"], 20), progress=False) is False
    assert compiled.notice_if_cold((["m"], 20)) is True
    assert capfd.readouterr().err == "note: compiling kernels (first run only, about 20 s)\n"
    monkeypatch.setattr(compiled, "cold_kernels", lambda modules: [])
    assert compiled.notice_if_cold((["m"], 20)) is False  # nothing cold
