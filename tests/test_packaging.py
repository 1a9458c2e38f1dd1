"""Packaging: a wheel built from the source distribution carries the shipped data.

The top-level ``value_tables/``, ``models/cvae/`` and ``dashboards/`` are the only committed
copy; ``setup.py`` copies them into wheels under ``loganalytics/_data/`` and MANIFEST.in puts
them into the sdist. Building sdist -> wheel (no install) checks both halves and that the copies
are byte-identical to the repository's files.
"""

from __future__ import annotations

import hashlib
import shutil
import subprocess
import sys
import tarfile
import zipfile
from pathlib import Path

import pytest

from loganalytics import resources

REPO = Path(__file__).resolve().parents[1]
# what a source distribution is built from: the build configuration, the package, the shipped data
SOURCES = ("pyproject.toml", "setup.py", "MANIFEST.in", "README.md", "loganalytics", "value_tables", "models/cvae",
           "dashboards")


def _build(backend_call: str, source: Path, out: Path) -> Path:
    code = f"import sys; from setuptools import build_meta; print(build_meta.{backend_call}({str(out)!r}))"
    proc = subprocess.run([sys.executable, "-c", code], cwd=source, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return out / proc.stdout.strip().splitlines()[-1]


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    pytest.importorskip("setuptools", minversion="77", reason="needs setuptools >= 77 (the test extra; SPDX license)")
    tmp = tmp_path_factory.mktemp("packaging")
    tree = tmp / "tree"
    for name in SOURCES:
        src = REPO / name
        if src.is_dir():
            shutil.copytree(src, tree / name, ignore=shutil.ignore_patterns("__pycache__", "*.pyc", "logs"))
        else:
            (tree / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, tree / name)
    dist = tmp / "dist"
    dist.mkdir()
    sdist = _build("build_sdist", tree, dist)
    with tarfile.open(sdist) as tar:
        tar.extractall(tmp / "unpacked", filter="data")
    (root,) = (tmp / "unpacked").iterdir()
    return _build("build_wheel", root, dist)


def _sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def test_the_wheel_carries_every_shipped_file_byte_for_byte(wheel):
    shipped = dict((inside, source) for source, inside in resources.shipped_files(REPO))
    names = {"tables": 0, "cvae": 0, "dashboards": 0}
    for inside in shipped:
        names[inside.split("/")[2]] += 1
    assert names["tables"] >= 5 and names["cvae"] == 2 and names["dashboards"] >= 1, names  # the four tables + params
    with zipfile.ZipFile(wheel) as zf:
        listed = set(zf.namelist())
        assert set(shipped) <= listed, sorted(set(shipped) - listed)
        for inside, source in shipped.items():
            assert _sha(zf.read(inside)) == _sha(source.read_bytes()), inside
        data = {n for n in listed if n.startswith("loganalytics/_data/")}
    assert data == set(shipped)  # nothing else (no build scripts, no stale copies)
    assert not any(n.startswith(("value_tables/", "models/", "dashboards/", "tests/")) for n in listed)
    assert "loganalytics/resources.py" in listed and "loganalytics/score/kernel.py" in listed


def test_resources_prefer_the_environment_then_the_package_then_the_checkout(tmp_path, monkeypatch):
    monkeypatch.delenv("LOGANALYTICS_TABLES", raising=False)
    assert resources.path("tables") == REPO / "value_tables"  # a checkout: no packaged copy here
    packaged = tmp_path / "_data"
    (packaged / "tables").mkdir(parents=True)
    monkeypatch.setattr(resources, "DATA_DIR", packaged)
    assert resources.path("tables") == packaged / "tables"
    monkeypatch.setenv("LOGANALYTICS_TABLES", str(tmp_path / "mine"))
    assert resources.path("tables") == tmp_path / "mine"  # an override is taken as given
    monkeypatch.setattr(resources, "source_root", lambda: None)
    monkeypatch.delenv("LOGANALYTICS_TABLES")
    (packaged / "tables").rmdir()
    from loganalytics.errors import InputError

    with pytest.raises(InputError, match="LOGANALYTICS_TABLES"):
        resources.path("tables")
    with pytest.raises(InputError, match="source checkout"):
        resources.path("benchmarks")
