"""``value_tables/manifest.json``: what each shipped table is and how it was built.

    python -m loganalytics.reach.manifest value_tables

One entry per table: file, size, checksum, grid (lo, hi, shape), spec, params (HOCBF-HJ),
build command, wall time, host, solver settings, closed-form check (Brake / Constant) and the
fallback count (HOCBF-HJ). Written atomically. Paths are recorded relative to the repository
(the parent of the tables' directory): absolute paths of the build machine in a build command or
a provenance record are rewritten (:func:`portable`), so the manifest is the same wherever it is built.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import sys
from pathlib import Path
from typing import Any

_KEEP = ("build_command", "wall_time_s", "host", "device", "accuracy", "scheme", "dissipation", "heading_boundary",
         "n_steps", "compile_s", "solve_s", "tool_version", "grid_preset", "fallback_states", "fallback_fraction",
         "closed_form_check", "verification", "verify")  # verify: the oracle figures (tables verify --write)


_ABS_PATH = re.compile(r"(?<![\w.~:/-])/[^\s'\"(),;]+")


def portable(obj: Any, root: Path) -> Any:
    """``obj`` (plain JSON) with every absolute path in its strings made relative to ``root``.

    A path outside ``root`` (e.g. another checkout of the repository) becomes its longest tail
    that exists under ``root`` (``/elsewhere/models/cvae`` -> ``models/cvae``), else
    ``<outside>/<last component>``."""
    root = Path(os.path.abspath(root))

    def rel(match: re.Match) -> str:
        path = match.group(0)
        try:
            common = os.path.commonpath([str(root), path])
        except ValueError:
            common = ""
        if common == str(root):
            return os.path.relpath(path, root)
        parts = [p for p in path.split("/") if p]
        for k in range(1, len(parts)):
            if (root.joinpath(*parts[k:])).exists():
                return "/".join(parts[k:])
        return "<outside>/" + (parts[-1] if parts else "")

    if isinstance(obj, str):
        return _ABS_PATH.sub(rel, obj)
    if isinstance(obj, list):
        return [portable(x, root) for x in obj]
    if isinstance(obj, dict):
        return {k: portable(v, root) for k, v in obj.items()}
    return obj


def manifest(directory: str | Path) -> dict[str, Any]:
    from loganalytics import tables

    directory = Path(directory)
    root = Path(os.path.abspath(directory)).parent
    entries = {}
    for concept, table in sorted(tables.load_dir(directory, check_manifest=False).items()):  # it is being rewritten
        path = directory / f"{concept}.npz"
        entries[concept] = {
            "file": path.name,
            "bytes": path.stat().st_size,
            "file_sha256": hashlib.sha256(path.read_bytes()).hexdigest(),
            "checksum": table.checksum,
            "grid": {"names": list(table.axis_names), "chart": table.chart, "lo": table.lo.tolist(),
                     "hi": table.hi.tolist(), "shape": list(table.shape), "nodes": int(table.values.size)},
            "unsafe_fraction": float((table.values < 0).mean()),
            "spec": table.spec,
            "params": table.params,
            **{k: table.metadata[k] for k in _KEEP if k in table.metadata},
        }
    params_file = directory / "hocbf_params.json"
    out: dict[str, Any] = {"tables": entries}
    if params_file.exists():
        params = json.loads(params_file.read_text(encoding="utf-8"))
        alphas = {k: params.get(k) for k in ("family", "alpha1", "alpha2")}
        out["hocbf_params"] = {"file": params_file.name, **alphas, "provenance": params.get("provenance"),
                               "provisional": "PROVISIONAL" in str(params.get("provenance", ""))}
        if "hocbf-hj" in entries:
            table_params = entries["hocbf-hj"]["params"] or {}
            # False: the shipped HOCBF-HJ table was built from other parameters than the file now holds
            # (rebuild: bash value_tables/build.sh hocbf-hj).
            entries["hocbf-hj"]["params_match_file"] = all(table_params.get(k) == v for k, v in alphas.items())
    return portable(out, root)


def write_manifest(directory: str | Path) -> Path:
    from loganalytics.atomic import atomic_write_text

    target = Path(directory) / "manifest.json"
    atomic_write_text(target, json.dumps(manifest(directory), indent=2, sort_keys=True) + "\n")
    return target


def refresh_manifest(directory: str | Path) -> Path | None:
    """Rewrite ``directory``'s manifest.json (:func:`write_manifest`) if it has one, so that a tables directory's
    manifest stays current when a table in it is added or replaced (``tables build`` calls this); a directory
    without a manifest gets none. Returns the manifest written, or None."""
    from loganalytics.tables.format import MANIFEST

    if not (Path(directory) / MANIFEST).exists():
        return None
    return write_manifest(directory)


if __name__ == "__main__":  # pragma: no cover
    print(write_manifest(sys.argv[1] if len(sys.argv) > 1 else "value_tables"))
