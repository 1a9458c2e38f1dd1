"""Whether numba kernels still have to be compiled: for the "first run only" notice of long commands.

The package's numba kernels are compiled on their first call and cached on disk (``cache=True``);
a cold first run spends tens of seconds compiling with nothing to show for it. :func:`cold_kernels`
says which kernels of some modules have no cache index yet, without compiling anything. It reads
numba's cache locator (no public API says where a dispatcher's cache lives): should that change,
it reports nothing rather than fail. :func:`notice_if_cold` prints the one-line notice of the long
commands (``import``, ``score``) before they compile:

- on stderr, and only when stderr is a terminal: piped or captured stderr stays what the CLI
  contract says it is (``warning:`` lines, and on failure one ``error:`` line);
- not with ``--no-progress`` (which means: warnings and errors only);
- only when a kernel the command uses is cold (the first run after an install or an upgrade).
"""

from __future__ import annotations

import contextlib
import importlib
import os
import sys
from collections.abc import Iterable

NOTICE = "note: compiling kernels (first run only, about {seconds} s)"
#: (modules, seconds a cold first run spends compiling them on the 2-core development machine)
IMPORT_KERNELS = (("loganalytics.io.kinematics",), 10)  # the Savitzky-Golay heading/steer pass
SCORE_KERNELS = (("loganalytics.io.kinematics", "loganalytics.pairs", "loganalytics.score.chunks",
                  "loganalytics.score.kernel", "loganalytics.reach.closed_form", "loganalytics.tables.lookup",
                  "loganalytics.tables.stack"), 20)  # + pair join, fused lookup


def _index_path(dispatcher) -> str | None:
    with contextlib.suppress(AttributeError, TypeError):
        return dispatcher._cache._cache_file._index_path
    return None


def cold_kernels(modules: Iterable[str]) -> list[str]:
    """``module.kernel`` names of the disk-cached numba kernels in ``modules`` not yet compiled and saved."""
    try:
        from numba.core.registry import CPUDispatcher
    except ImportError:  # pragma: no cover - numba is a dependency
        return []
    cold = []
    for name in modules:
        module = importlib.import_module(name)
        for attr, obj in sorted(vars(module).items()):
            if isinstance(obj, CPUDispatcher) and obj.__module__ == name:
                path = _index_path(obj)
                if path is not None and not os.path.exists(path):
                    cold.append(f"{name}.{attr}")
    return cold


def _stderr_is_terminal() -> bool:
    isatty = getattr(sys.stderr, "isatty", None)
    return bool(isatty and isatty())


def notice_if_cold(kernels: tuple[Iterable[str], float], progress: bool = True) -> bool:
    """Print :data:`NOTICE` on stderr if ``progress``, stderr is a terminal and a kernel of ``kernels``
    (``(modules, seconds)``, e.g. :data:`SCORE_KERNELS`) is cold (:func:`cold_kernels`); returns whether
    it printed. The CLI's one line, before the work starts: ``compiled.notice_if_cold(compiled.SCORE_KERNELS,
    progress)``."""
    modules, seconds = kernels
    if not progress or not _stderr_is_terminal() or not cold_kernels(modules):
        return False
    print(NOTICE.format(seconds=f"{seconds:g}"), file=sys.stderr, flush=True)
    return True
