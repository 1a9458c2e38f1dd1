"""Value-table headers are checked against the stored array before anything is allocated (issue 14).

A 3.7 MB table whose header declared 2e8 nodes on one axis used to allocate 1.6 GB of axis
coordinates before any check; one whose axes disagree with the array was refused only after the
array was read. Both are now refused from the declared sizes, in bounded memory.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from fuzz import corpus
from loganalytics import tables
from loganalytics.errors import InputError


def _rewrite_header(src, dst, edit) -> None:
    with np.load(src, allow_pickle=False) as npz:
        header, values = json.loads(npz["header"].tobytes()), npz["values"]
    edit(header)
    np.savez_compressed(dst, values=values, header=np.frombuffer(json.dumps(header).encode(), np.uint8))


@pytest.fixture
def table_file(tmp_path):
    return tables.save(corpus.value_table("brake"), tmp_path / "brake.npz")


def test_a_header_declaring_too_many_nodes_is_refused_before_allocating(table_file, tmp_path):
    bad = tmp_path / "huge.npz"
    _rewrite_header(table_file, bad, lambda h: h["axes"][0].update(n=200_000_000))
    code = textwrap.dedent(f"""
        import resource
        from loganalytics import tables
        from loganalytics.errors import InputError
        base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        try:
            tables.load({str(bad)!r})
        except InputError as exc:
            print(exc)
        print((resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - base) // 1024)
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split("\n")
    assert "declares" in out[0] and "nodes" in out[0], out
    assert int(out[1]) < 200, f"loading grew the peak RSS by {out[1]} MiB"  # 2e8 float64 coordinates: 1.6 GB


def test_axes_that_disagree_with_the_stored_array_are_refused_from_its_header(table_file, tmp_path):
    bad = tmp_path / "mismatch.npz"
    _rewrite_header(table_file, bad, lambda h: h["axes"][1].update(n=h["axes"][1]["n"] + 1))
    with pytest.raises(InputError, match="values have shape"):
        tables.load(bad)
