"""Where the data that ships with loganalytics is found: value tables, the CVAE model, dashboards.

Each resource is looked up in this order:

1. its environment variable (``LOGANALYTICS_TABLES``, ``LOGANALYTICS_CVAE``,
   ``LOGANALYTICS_DASHBOARDS``), when set;
2. the copy inside the installed package, ``loganalytics/_data/<name>/``, which the build hook
   in ``setup.py`` makes when a wheel is built (the repository never commits it);
3. the repository's own top-level directory (``value_tables/``, ``models/cvae/``,
   ``dashboards/``, ``benchmarks/``), the source of truth, when loganalytics runs from a source
   checkout or an editable install.

This module uses the standard library only: ``setup.py`` loads it by path, before the package
can be imported, to learn which files to copy (:func:`shipped_files`).

>>> path("tables").is_dir()
True
>>> sorted(p.name for p in path("cvae").iterdir())
['cvae.json', 'cvae.msgpack']
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Iterator
from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parent
DATA_DIR = PACKAGE_DIR / "_data"  # the packaged copies (wheels only)


@dataclasses.dataclass(frozen=True)
class Resource:
    """One shipped directory: ``source`` relative to the repository root, the ``files`` (glob
    patterns) that go into a wheel (none: not shipped, found only in a checkout), and the
    environment variable that overrides its location."""

    name: str
    source: str
    files: tuple[str, ...]
    env: str | None = None


RESOURCES: dict[str, Resource] = {r.name: r for r in (
    Resource("tables", "value_tables", ("*.npz", "*.json", "README.md"), "LOGANALYTICS_TABLES"),
    Resource("cvae", "models/cvae", ("cvae.json", "cvae.msgpack"), "LOGANALYTICS_CVAE"),
    Resource("dashboards", "dashboards", ("*.json",), "LOGANALYTICS_DASHBOARDS"),
    Resource("benchmarks", "benchmarks", ()),  # not shipped: `loganalytics bench` runs from a checkout
)}


def source_root() -> Path | None:
    """The repository root when this package runs from a source checkout (or an editable install)."""
    root = PACKAGE_DIR.parent
    return root if (root / "pyproject.toml").is_file() and (root / "loganalytics").is_dir() else None


def candidates(name: str) -> list[Path]:
    """Where :func:`path` looks for resource ``name``, in order (only the places that apply)."""
    resource = RESOURCES[name]
    found = []
    if resource.env and os.environ.get(resource.env):
        found.append(Path(os.environ[resource.env]).expanduser())
    if resource.files:
        found.append(DATA_DIR / resource.name)
    root = source_root()
    if root is not None:
        found.append(root / resource.source)
    return found


def path(name: str) -> Path:
    """The directory of resource ``name`` (a key of :data:`RESOURCES`).

    An environment override is returned as given, existing or not (the caller's error names
    it); otherwise the first existing place. Nowhere: :class:`~loganalytics.errors.InputError`.
    """
    places = candidates(name)
    resource = RESOURCES[name]
    if resource.env and os.environ.get(resource.env):
        return places[0]
    for place in places:
        if place.is_dir():
            return place
    from loganalytics.errors import InputError

    if not resource.files:
        raise InputError(None, f"{resource.source}/ is not installed with the package: run from a source checkout "
                               "of loganalytics")
    raise InputError(None, f"the {resource.source}/ data that loganalytics ships was not found (looked in "
                           f"{', '.join(str(p) for p in places)}); set {resource.env} to its directory")


def portable(path: str | os.PathLike) -> str:
    """``path`` as outputs record it: relative to the source checkout, or to the installed package's
    parent, when inside one (``models/cvae``, ``loganalytics/_data/cvae``), else as given; so a
    recorded path never names the machine that made the file."""
    resolved = Path(path).resolve()
    for base in (source_root(), PACKAGE_DIR.parent):
        if base is not None and resolved.is_relative_to(base):
            return resolved.relative_to(base).as_posix()
    return str(path)


def shipped_files(root: str | os.PathLike) -> Iterator[tuple[Path, str]]:
    """``(source file, path inside the package)`` of every file a wheel carries, for a repository at ``root``."""
    root = Path(root)
    for resource in RESOURCES.values():
        directory = root / resource.source
        for pattern in resource.files:
            for file in sorted(directory.glob(pattern)):
                if file.is_file():
                    yield file, f"loganalytics/_data/{resource.name}/{file.name}"
