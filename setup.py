"""Build hook: wheels carry a copy of the shipped data (see loganalytics/resources.py).

The repository's top-level ``value_tables/``, ``models/cvae/`` and ``dashboards/`` stay the only
committed copy; building a wheel copies the files :func:`loganalytics.resources.shipped_files`
names into ``loganalytics/_data/``. Editable installs copy nothing: they read the checkout.
Everything else about the package is declared in pyproject.toml.
"""

import importlib.util
import shutil
import sys
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

ROOT = Path(__file__).resolve().parent


def _resources():
    """loganalytics/resources.py, loaded by path (the package itself is not importable while it builds)."""
    spec = importlib.util.spec_from_file_location("_loganalytics_resources", ROOT / "loganalytics" / "resources.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


class build_py_with_data(build_py):
    def run(self):
        super().run()
        if getattr(self, "editable_mode", False):
            return
        target = Path(self.build_lib) / "loganalytics" / "_data"
        shutil.rmtree(target, ignore_errors=True)  # no stale copies from an earlier build
        for source, inside in _resources().shipped_files(ROOT):
            dest = Path(self.build_lib) / inside
            dest.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(source, dest)


setup(cmdclass={"build_py": build_py_with_data})
