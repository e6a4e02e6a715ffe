"""Experiment grids: run one function over many parameter cells, locally or on Ray, resumably.

See :func:`bnrl.experiments.grid.run_grid`.
"""

from bnrl.experiments.grid import BACKENDS, cell_key, grid, run_grid

__all__ = ["BACKENDS", "cell_key", "grid", "run_grid"]
