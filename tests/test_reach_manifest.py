"""value_tables/manifest.json records repository-relative paths only (no build machine's absolute paths); a tables
directory's manifest is refreshed when a table in it is built (refresh_manifest, called by ``tables build``)."""

import json
from pathlib import Path

from loganalytics import reach, tables
from loganalytics.cli import main
from loganalytics.reach.manifest import portable, refresh_manifest, write_manifest

REPO = Path(__file__).resolve().parents[1]


def test_absolute_paths_become_repository_relative(tmp_path):
    (tmp_path / "models" / "cvae").mkdir(parents=True)
    record = {"cmd": f"tables build --out {tmp_path}/value_tables/x.npz --grid default",
              "model": "/elsewhere/checkout/models/cvae", "note": "split (/elsewhere/checkout/models/cvae), done",
              "url": "https://example.org/a/b", "other": ["/nowhere/at/all.json", "relative/path"]}
    out = portable(record, tmp_path)
    assert out["cmd"] == "tables build --out value_tables/x.npz --grid default"
    assert out["model"] == "models/cvae" and out["note"] == "split (models/cvae), done"
    assert out["url"] == "https://example.org/a/b"
    assert out["other"] == ["<outside>/all.json", "relative/path"]


def test_the_shipped_manifest_has_no_absolute_paths():
    text = (REPO / "value_tables" / "manifest.json").read_text(encoding="utf-8")
    strings = []

    def walk(x):
        if isinstance(x, str):
            strings.append(x)
        elif isinstance(x, dict):
            for v in x.values():
                walk(v)
        elif isinstance(x, list):
            for v in x:
                walk(v)

    walk(json.loads(text))
    assert strings and not [s for s in strings if s.startswith("/") or " /" in s or "(/" in s]


def _listed(directory):
    return {c: e["checksum"] for c, e in json.loads((directory / "manifest.json").read_text())["tables"].items()}


def test_refresh_rewrites_an_existing_manifest_only(tmp_path):
    with_manifest, without = tmp_path / "listed", tmp_path / "plain"
    brake = reach.synthesize("brake", grid=(5, 5, 3, 3, 3, 3), method="closed-form")
    constant = reach.synthesize("constant", grid=(5, 5, 3, 3, 3, 3), method="closed-form")
    tables.save(brake, with_manifest)
    write_manifest(with_manifest)
    tables.save(constant, with_manifest)  # added after the manifest was written: not listed yet
    assert _listed(with_manifest) == {"brake": brake.checksum}
    assert refresh_manifest(with_manifest) == with_manifest / "manifest.json"
    assert _listed(with_manifest) == {"brake": brake.checksum, "constant": constant.checksum}
    tables.save(brake, without)
    assert refresh_manifest(without) is None and not (without / "manifest.json").exists()


def test_tables_build_refreshes_the_output_directorys_manifest(tmp_path):
    build = ["tables", "build", "--method", "closed-form", "--grid", "5,5,3,3,3,3", "--no-progress"]
    listed, plain = tmp_path / "listed", tmp_path / "plain"
    assert main([*build, "--concept", "brake", "--out", str(listed)]) == 0
    write_manifest(listed)
    assert main([*build, "--concept", "constant", "--out", str(listed / "constant.npz")]) == 0
    assert _listed(listed) == {c: tables.load(listed / f"{c}.npz").checksum for c in ("brake", "constant")}
    assert main([*build, "--concept", "brake", "--out", str(plain)]) == 0
    assert not (plain / "manifest.json").exists()
