"""value_tables/manifest.json records repository-relative paths only (no build machine's absolute paths)."""

import json
from pathlib import Path

from loganalytics.reach.manifest import portable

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
