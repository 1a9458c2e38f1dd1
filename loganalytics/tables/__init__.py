"""Value tables: the HJ value function of one safety concept on a uniform 6-D grid.

- :class:`ValueTable` (``table.py``): the immutable table type with ``value``, ``inside``,
  ``lookup``, ``gradient``, ``safe_controls`` and ``checksum``;
- :func:`save` / :func:`load` / :func:`load_dir` / :func:`default_dir` (``format.py``): the
  compressed ``.npz`` format with a JSON header, format version and checksum;
- the fused numba lookup kernels and their numpy reference (``lookup.py``);
- :class:`TableSet` / :class:`TableStack` (``stack.py``): several concepts on one grid, looked up in
  one fused pass (what the scorer uses);
- :class:`SafeControls` (``controls.py``): the ego's safety-preserving control set;
- :func:`confusion` (``confusion.py``): paper Table II's volumetric confusion matrix.

See docs/tables.md.
"""

from loganalytics.tables.confusion import confusion
from loganalytics.tables.controls import SafeControls
from loganalytics.tables.format import FORMAT_NAME, FORMAT_VERSION, default_dir, load, load_dir, read_header, save
from loganalytics.tables.stack import TableSet, TableStack
from loganalytics.tables.table import AXIS_NAMES, AXIS_UNITS, KNOWN_CONCEPTS, ValueTable

__all__ = [
    "AXIS_NAMES",
    "AXIS_UNITS",
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "KNOWN_CONCEPTS",
    "SafeControls",
    "TableSet",
    "TableStack",
    "ValueTable",
    "confusion",
    "default_dir",
    "load",
    "load_dir",
    "read_header",
    "save",
]
