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
