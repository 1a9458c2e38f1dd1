"""Whether numba kernels still have to be compiled: for the "first run only" notice of long commands.

The package's numba kernels are compiled on their first call and cached on disk (``cache=True``);
a cold first run spends tens of seconds compiling with nothing to show for it. :func:`cold_kernels`
says which kernels of some modules have no cache index yet, without compiling anything. It reads
numba's cache locator (no public API says where a dispatcher's cache lives): should that change,
it reports nothing rather than fail.
"""

from __future__ import annotations

import contextlib
import importlib
import os
from collections.abc import Iterable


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
