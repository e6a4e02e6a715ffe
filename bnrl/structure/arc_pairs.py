"""The data of one arc inside a learned DAG, as a direction judge sees it (Sec. 3.2: "with the other parents
of the child regressed out"), and the check that a graph and a data table belong together.

:func:`check_graph_data` validates a (graph, data) input once at the boundary; :func:`arc_pair` builds the
pair ``(x, y)`` for the arc ``parent -> child`` from the residuals of both columns on the child's other
parents (:func:`residualise`).
"""

from __future__ import annotations

from collections.abc import Hashable

import networkx as nx
import numpy as np
import pandas as pd

from bnrl.data.loading import as_data_frame
from bnrl.errors import ConstantColumnError, DataError, NodeMismatchError
from bnrl.graphs import check_dag, to_digraph
from bnrl.structure.judges import as_sample

__all__ = ["arc_pair", "check_graph_data", "residualise"]


def check_graph_data(graph, data) -> tuple[nx.DiGraph, pd.DataFrame]:
    """Validate ``data`` (bnrl rules: numeric, finite, no constant column) and ``graph`` (a DAG over exactly
    its columns). Returns ``(DiGraph, float frame)``. Raises DataError / ConstantColumnError, GraphError /
    CyclicGraphError or NodeMismatchError (naming the missing and extra nodes)."""
    frame = as_data_frame(data, purpose="judging arcs", min_columns=1, source="direction data")
    g = to_digraph(graph, nodes=None) if not isinstance(graph, nx.DiGraph) else graph
    nodes, columns = list(g.nodes), list(frame.columns)
    missing = [c for c in columns if c not in set(nodes)]
    extra = [n for n in nodes if n not in set(columns)]
    if missing or extra:
        raise NodeMismatchError(
            f"the graph's nodes do not match the data's columns: missing from the graph {missing}, extra in "
            f"the graph (not data columns) {extra}; pass a graph over exactly the data's columns"
        )
    g = check_dag(g)
    return to_digraph(g, nodes=columns), frame


def residualise(child, parents_data) -> np.ndarray:
    """Residual of the least-squares regression (with intercept) of ``child`` on the columns of
    ``parents_data`` (an ``n x p`` array, ``p`` may be 0: then ``child`` is only centred)."""
    c = as_sample(child, "child")
    z = np.asarray(parents_data, dtype="float64")
    if z.ndim == 1:
        z = z[:, None]
    if z.shape[0] != len(c):
        raise DataError(f"child has {len(c)} samples but parents_data has {z.shape[0]} rows")
    design = np.column_stack([np.ones(len(c)), z])
    beta, *_ = np.linalg.lstsq(design, c, rcond=None)
    return c - design @ beta


def arc_pair(graph: nx.DiGraph, data: pd.DataFrame, parent: Hashable, child: Hashable):
    """The pair ``(x, y)`` a judge sees for the arc ``parent -> child`` of ``graph``.

    "With the other parents of the child regressed out": let ``Z`` be the parents of ``child`` in ``graph``
    other than ``parent``. Both ``x = data[parent]`` and ``y = data[child]`` are replaced by their residuals
    from a linear least-squares regression (with intercept) on ``Z`` (:func:`residualise`). In a linear SEM
    ``y = b x + c Z + e`` this leaves ``y_res = b x_res + e`` with ``e`` independent of ``x_res``, i.e. a
    clean bivariate pair in the arc's direction. Without other parents the pair is the raw columns. Raises
    :class:`~bnrl.errors.ConstantColumnError` naming the column if either member is constant, or becomes
    constant once ``Z`` is regressed out (an exact linear function of the other parents).
    """
    others = [p for p in graph.predecessors(child) if p != parent]
    out = []
    z = data[others].to_numpy(dtype="float64") if others else np.empty((len(data), 0))
    for name in (parent, child):
        col = data[name].to_numpy(dtype="float64")
        if not col.std() > 0:
            raise ConstantColumnError(
                f"column {name!r} is constant, so the arc {parent!r} -> {child!r} cannot be judged; remove it"
            )
        r = residualise(col, z) if others else col - col.mean()
        if not r.std() > 1e-9 * col.std():
            raise ConstantColumnError(
                f"column {name!r} is constant once the other parents {others} of {child!r} are regressed out "
                f"(an exact linear function of them), so the arc {parent!r} -> {child!r} cannot be judged"
            )
        out.append(r)
    return out[0], out[1]
