"""Modules that are also functions: ``loganalytics.score`` and ``loganalytics.report``.

Each is a module whose names other code imports (``from loganalytics import score;
score.read_scored(...)``) and, at the top level, the API function of the same name
(``loganalytics.score(log)``). An attribute cannot be both, since importing a submodule binds
its name on the parent package; so the module itself becomes callable, through the class
assignment the Python data model documents for customizing module behaviour.
"""

from __future__ import annotations

import importlib
import sys
import types


def callable_as(module_name: str, target: str) -> None:
    """Make the module ``module_name`` callable as ``target``, ``"module:function"`` (imported on the first call)."""
    target_module, function = target.split(":")

    class CallableModule(types.ModuleType):
        def __call__(self, *args, **kwargs):
            return getattr(importlib.import_module(target_module), function)(*args, **kwargs)

    CallableModule.__call__.__doc__ = f"Calls :func:`{target_module}.{function}`."
    sys.modules[module_name].__class__ = CallableModule
