"""HJ synthesis of the four safety concepts into value tables (docs/design.md §6, paper §III, §V).

One small module per concept, all ``hj_reachability.Dynamics`` subclasses that override
``hamiltonian`` and ``partial_max_magnitudes``:

- ``games.py``: WC-HJ, the worst-case game (ego maximizes, contender minimizes, bang-bang);
- ``hocbf_game.py``: HOCBF-HJ, the contender-first game restricted by the learned HOCBF
  constraint, exact by vertex enumeration, with the WC fallback where no contender control
  leaves the ego a feasible reply;
- ``fixed.py``: Brake and Constant as fixed-control Hamiltonians; ``closed_form.py``: their
  exact open-loop values;
- ``boxes.py``: the saturated control boxes and the dissipation bound;
- ``grids.py``: grid presets; ``synthesize.py``: the solve loop and :func:`synthesize`.
"""

from loganalytics.reach import synthesize as synthesize_module
from loganalytics.reach.closed_form import closed_form_value
from loganalytics.reach.grids import PRESETS, grid_preset, parse_grid
from loganalytics.reach.synthesize import ACCURACIES, CONCEPTS, make_game, solve_tube, synthesize

__all__ = [
    "ACCURACIES",
    "CONCEPTS",
    "PRESETS",
    "closed_form_value",
    "grid_preset",
    "make_game",
    "parse_grid",
    "solve_tube",
    "synthesize",
    "synthesize_module",
]
