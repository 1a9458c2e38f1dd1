"""Run the CLI in a subprocess and measure that command's own peak RSS.

The command runs under a small wrapper process: Linux keeps a process's peak RSS across execve, so a
child forked straight from a (by now large) pytest process would report pytest's own peak.
"""

from __future__ import annotations

import subprocess
import sys

_WRAPPER = """
import os, subprocess, sys
child = subprocess.Popen([sys.executable, "-m", "loganalytics", *sys.argv[1:]], stdout=subprocess.DEVNULL)
_, status, usage = os.wait4(child.pid, 0)
print(os.waitstatus_to_exitcode(status), usage.ru_maxrss)
"""


def run_cli(*argv: str, timeout: float = 600) -> tuple[int, float, str]:
    """``loganalytics *argv`` in a subprocess: ``(status, its own peak RSS in GiB, stderr)``."""
    done = subprocess.run([sys.executable, "-c", _WRAPPER, *argv], capture_output=True, text=True, timeout=timeout)
    code, kib = (int(x) for x in done.stdout.split())
    return code, kib / 2**20, done.stderr
