"""The discrete skeleton of a Bayesian network: nodes, their states and their parents (no torch, no pgmpy).

:class:`CPTStructure` is what :class:`bnrl.models.cpt.CPTPosterior`, the batched queries
(:mod:`bnrl.inference.batched`) and a model file's stored posterior (:mod:`bnrl.models.posterior_file`)
share; it imports only numpy and pandas, so a query from a model file starts fast. Column order follows
pgmpy's ``TabularCPD``: the parent configurations are counted in mixed radix with the LAST parent varying
fastest.
"""

from __future__ import annotations

import math
from collections.abc import Hashable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from bnrl.checks import case_hint
from bnrl.errors import DataError, ModelError, NodeMismatchError

__all__ = ["CPTStructure"]


# ----------------------------------------------------------------------------------------------------------
# structure
# ----------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class CPTStructure:
    """The discrete skeleton of B = <G, P> (Sec 2.1, eqs. 4-5): nodes, their states and their parents.

    Parameters
    ----------
    nodes : list
        Node names in a topological order (every parent before its children).
    states : dict
        ``node -> list of states``; the code of a state is its position in the list.
    parents : dict
        ``node -> list of parents``, in the CPT's column order (the last parent varies fastest).

    Examples
    --------
    >>> s = CPTStructure(["a", "b", "c"], {"a": [0, 1], "b": ["x", "y", "z"], "c": [0, 1]},
    ...                  {"a": [], "b": [], "c": ["a", "b"]})
    >>> s.n_cols("c"), s.column_index("c", {"a": 1, "b": 2})
    (6, 5)
    """

    nodes: list[Hashable]
    states: dict[Hashable, list]
    parents: dict[Hashable, list[Hashable]]
    cardinalities: dict[Hashable, int] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        nodes = list(self.nodes)
        if len(set(nodes)) != len(nodes):
            raise ModelError(f"nodes repeat: {nodes}")
        for role, mapping in (("states", self.states), ("parents", self.parents)):
            missing = [v for v in nodes if v not in mapping]
            extra = [v for v in mapping if v not in set(nodes)]
            if missing or extra:
                raise NodeMismatchError(
                    f"{role} do not name the structure's nodes: missing {missing}, extra {extra}"
                )
        seen: set = set()
        for v in nodes:
            if len(self.states[v]) < 1 or len(set(self.states[v])) != len(self.states[v]):
                raise ModelError(f"node {v!r} needs at least one state and no repeats, got {self.states[v]}")
            late = [p for p in self.parents[v] if p not in seen]
            if late:
                raise ModelError(
                    f"nodes are not in topological order: parent(s) {late} of {v!r} come after it "
                    "(or are not nodes); list every parent before its children"
                )
            seen.add(v)
        object.__setattr__(self, "nodes", nodes)
        object.__setattr__(self, "cardinalities", {v: len(self.states[v]) for v in nodes})

    def card(self, node: Hashable) -> int:
        """Number of states of ``node``."""
        return self.cardinalities[node]

    def n_cols(self, node: Hashable) -> int:
        """Number of parent configurations of ``node`` (1 for a root): the CPT's column count."""
        return math.prod(self.cardinalities[p] for p in self.parents[node])

    def shape(self, node: Hashable) -> tuple[int, int]:
        """``(n_cols, card)``: the shape of ``theta_{node}`` and of its concentration array."""
        return self.n_cols(node), self.card(node)

    def column_index(self, node: Hashable, codes: Mapping[Hashable, Any]):
        """Column index of each parent configuration: mixed radix, last parent varying fastest.

        ``codes[p]`` holds the state codes of parent ``p`` (ints, numpy arrays or torch tensors, broadcast
        together). Returns ``0`` for a root, matching pgmpy's ``TabularCPD`` column order.
        """
        index: Any = 0
        for p in self.parents[node]:
            index = index * self.cardinalities[p] + codes[p]
        return index

    def column_labels(self, node: Hashable) -> list[str]:
        """A label ``"p1=s1, p2=s2"`` per column, in column order (``""`` for a root's single column)."""
        parents = self.parents[node]
        if not parents:
            return [""]
        grids = np.meshgrid(*[np.arange(self.cardinalities[p]) for p in parents], indexing="ij")
        flat = [g.reshape(-1) for g in grids]
        return [
            ", ".join(f"{p}={self.states[p][int(f[k])]}" for p, f in zip(parents, flat, strict=True))
            for k in range(self.n_cols(node))
        ]

    def encode(self, data: pd.DataFrame) -> dict:
        """State codes of each column as ``torch.long`` tensors; a missing cell (NaN/None) becomes ``-1``.

        Raises :class:`~bnrl.errors.DataError` naming the column, the unknown values and the allowed states.
        Integer-valued floats match integer or string states (``1.0`` matches ``1`` and ``"1"``), and numbers
        match their string form, so a CSV read with numeric columns fits a network with string states.
        """
        import torch

        out = {}
        for v in self.nodes:
            col = data[v]
            lookup = _state_lookup(self.states[v])
            missing = col.isna().to_numpy()
            codes = np.full(len(col), -1, dtype=np.int64)
            observed = col[~missing]
            uniques = pd.unique(observed)
            mapped = {u: _find_code(u, lookup) for u in uniques}
            bad = [u for u, c in mapped.items() if c is None]
            if bad:
                shown = ", ".join(repr(_plain(b)) for b in bad[:10])
                raise DataError(
                    f"column {v!r} holds value(s) {shown} that are not states of node {v!r}"
                    f"{case_hint(bad[0], self.states[v])}; its allowed states are {list(self.states[v])} "
                    "(missing cells may be NaN)"
                )
            codes[~missing] = observed.map(mapped).to_numpy(dtype=np.int64)
            out[v] = torch.as_tensor(codes, dtype=torch.long)
        return out


def _plain(value):
    return value.item() if isinstance(value, np.generic) else value


def _state_lookup(states: Sequence) -> dict:
    lookup: dict = {}
    for k, s in enumerate(states):
        lookup.setdefault(("raw", _plain(s)), k)
        lookup.setdefault(("str", str(_plain(s))), k)
    return lookup


def _find_code(value, lookup: dict) -> int | None:
    value = _plain(value)
    for key in (("raw", value), ("str", str(value))):
        try:
            if key in lookup:
                return lookup[key]
        except TypeError:  # unhashable cell
            return None
    if isinstance(value, float) and value.is_integer():
        return _find_code(int(value), lookup)
    return None
