"""Every node's marginal for a whole batch of CPT sets at once, by message passing on one junction tree.

:func:`bnrl.inference.batched.batched_query` answers one query (a target set) per contraction; a view that
shows every node's posterior would pay one contraction per node. Here the network is compiled once into a
junction tree (the moral graph triangulated by the min-fill heuristic, :func:`networkx.algorithms.
approximation.treewidth_min_fill_in`, whose bags are the cliques), and a two-pass schedule
gives the marginal of every node from one upward message per clique and, downward, one belief per clique
(the Hugin form: a child's message is the clique belief summed onto the separator, divided by the child's own
upward message; Lauritzen & Spiegelhalter 1988; Jensen, Lauritzen & Olesen 1990; Koller & Friedman 2009,
Sec 10.3), each a contraction with a leading batch axis over the S CPT draws.

Evidence and interventions change the factors, never the tree:

* evidence ``X = x`` multiplies X's CPT by the indicator of ``x`` (the likelihood of the observation);
* ``do(X = x)`` replaces X's CPT by the indicator of ``x`` for every parent configuration, which is the
  truncated factorisation P(v | do(x)) = prod_{i not in X} P(v_i | pa_i) at X = x (eq. 6 on the mutilated
  graph), so the same tree answers it.

Every factor keeps its shape, so each contraction is compiled once per number of draws
(:func:`opt_einsum.contract_expression`) and a new assignment only reruns the numbers. Messages are
normalised per draw (the marginals are normalised anyway), which keeps products of many small
probabilities from underflowing. The answers equal :func:`~bnrl.inference.batched.batched_query`'s, node by
node (tests check it).
"""

from __future__ import annotations

import math
from collections.abc import Hashable, Mapping

import networkx as nx
import numpy as np
import opt_einsum
from networkx.algorithms.approximation import treewidth_min_fill_in

from bnrl.errors import QueryError
from bnrl.inference.exact import check_assignment

__all__ = ["BatchedJunctionTree"]


class BatchedJunctionTree:
    """A junction tree of one network's structure, answering all marginals for S CPT sets per call.

    Parameters
    ----------
    structure : bnrl.models.cpt_structure.CPTStructure
        Nodes, states and parents (each CPT's column order: the last parent varies fastest).

    Attributes
    ----------
    cliques : list of tuple
        The bags of the tree, each a tuple of nodes.
    treewidth : int
        The largest bag's size minus one.
    """

    def __init__(self, structure) -> None:
        self.structure = structure
        nodes = list(structure.nodes)
        self._symbol = {v: opt_einsum.get_symbol(k + 1) for k, v in enumerate(nodes)}
        self._batch = opt_einsum.get_symbol(0)
        moral = nx.Graph()
        moral.add_nodes_from(nodes)
        for v in nodes:
            family = [*structure.parents[v], v]
            moral.add_edges_from((a, b) for i, a in enumerate(family) for b in family[i + 1:])
        self.cliques: list[tuple] = []
        tree = nx.Graph()
        for comp in nx.connected_components(moral):
            sub = moral.subgraph(comp)
            if sub.number_of_nodes() == 1:
                decomposition = nx.Graph()
                decomposition.add_node(frozenset(sub.nodes))
            else:
                _, decomposition = treewidth_min_fill_in(sub)
            order = {v: k for k, v in enumerate(nodes)}
            rename = {bag: len(self.cliques) + k for k, bag in enumerate(decomposition.nodes)}
            self.cliques += [tuple(sorted(bag, key=order.get)) for bag in decomposition.nodes]
            tree.add_nodes_from(rename.values())
            tree.add_edges_from((rename[a], rename[b]) for a, b in decomposition.edges)
        roots = [min(c) for c in nx.connected_components(tree)]
        self.treewidth = max(len(c) for c in self.cliques) - 1
        # every family sits in a bag holding it (a family is a clique of the moral graph): the smallest one
        self._home = {}
        for v in nodes:
            family = {*structure.parents[v], v}
            self._home[v] = min((k for k, c in enumerate(self.cliques) if family <= set(c)),
                                key=lambda k: (len(self.cliques[k]), k))
        self._factors = {k: [v for v in nodes if self._home[v] == k] for k in range(len(self.cliques))}
        # the schedule: parents and children of each clique, cliques in breadth-first order from the roots
        self._parent: dict[int, int | None] = {}
        self._order: list[int] = []
        for r in roots:
            self._parent[r] = None
            for a, b in nx.bfs_edges(tree, r):
                self._parent[b] = a
            self._order += [r, *(b for _, b in nx.bfs_edges(tree, r))]
        self._children = {k: [c for c in self._order if self._parent[c] == k] for k in self._order}
        # where each node's marginal is read: the smallest table holding it, a clique's belief or the share of a
        # separator (the belief summed onto it, which the downward pass computes anyway)
        tables = [((k, None), self.cliques[k]) for k in self._order]
        tables += [((k, c), self._separator(k, c)) for k in self._order for c in self._children[k]]
        self._read = {}
        for v in nodes:
            key, scope = min(((key, scope) for key, scope in tables if v in scope),
                             key=lambda t: math.prod(structure.card(u) for u in t[1]))
            self._read[v] = (key, scope)
        self._compiled: dict[int, dict] = {}

    # --- compiling ---------------------------------------------------------------------------------------
    # the batch axis is the LAST one: every product and sum then runs over contiguous rows of S draws, a few
    # times faster in numpy than with the draws first and many small axes inside
    def _subscript(self, variables) -> str:
        return "".join(self._symbol[v] for v in variables) + self._batch

    def _shape(self, n: int, variables) -> tuple[int, ...]:
        return (*(self.structure.card(v) for v in variables), n)

    def _separator(self, a: int, b: int) -> tuple:
        return tuple(v for v in self.cliques[a] if v in set(self.cliques[b]))

    def _compile(self, n: int) -> dict:
        """The contractions for ``n`` draws: each clique's potential, each upward message, each clique's belief."""
        if n in self._compiled:
            return self._compiled[n]
        s = self.structure
        out: dict = {"potential": {}, "up": {}, "belief": {}}
        fam = {v: [*s.parents[v], v] for v in s.nodes}
        for k, clique in enumerate(self.cliques):
            ins = [self._subscript(fam[v]) for v in self._factors[k]]
            shapes = [self._shape(n, fam[v]) for v in self._factors[k]]
            covered = {u for v in self._factors[k] for u in fam[v]}
            rest = tuple(v for v in clique if v not in covered)
            if not ins:  # a bag holding no family: a constant potential (ones)
                out["potential"][k] = None
                continue
            if rest:  # bag variables no family of this bag holds: the potential is constant along them
                ins.append("".join(self._symbol[v] for v in rest))
                shapes.append(self._shape(n, rest)[:-1])
            out["potential"][k] = (rest, _expression(",".join(ins) + "->" + self._subscript(clique), shapes))

        def product(k: int, neighbours: list[int], to: tuple):
            """The potential of clique k times the messages from ``neighbours``, summed onto ``to``."""
            ins = [self._subscript(self.cliques[k])] + [self._subscript(self._separator(j, k)) for j in neighbours]
            shapes = [self._shape(n, self.cliques[k])] + [self._shape(n, self._separator(j, k)) for j in neighbours]
            return _expression(",".join(ins) + "->" + self._subscript(to), shapes)

        for k in self._order:
            up = self._parent[k]
            if up is not None:
                out["up"][k] = product(k, self._children[k], self._separator(k, up))
            near = self._children[k] + ([up] if up is not None else [])
            out["belief"][k] = (near, product(k, near, self.cliques[k]))
        self._compiled[n] = out
        return out

    # --- answering ---------------------------------------------------------------------------------------
    def marginals(self, cpts: Mapping[Hashable, np.ndarray], evidence=None, do=None) -> dict[Hashable, np.ndarray]:
        """P(v | evidence, do(...)) for every node v under each of S CPT sets: ``node -> (S, card)``.

        ``cpts`` maps every node to ``(S, n_cols, card)`` (numpy), as
        :meth:`~bnrl.models.posterior_file.DirichletNetwork.posterior_samples` returns them. An evidence
        node's marginal is the indicator of its state, an intervened node's that of its set state. Evidence of
        probability zero under some draw is a :class:`~bnrl.errors.QueryError`, as in ``batched_query``.
        """
        s = self.structure
        evidence, do = dict(evidence or {}), dict(do or {})
        check_assignment(s.nodes, s.states, [], evidence, do)
        n = int(next(iter(cpts.values())).shape[0])
        plan = self._compile(n)
        factors = {}
        for v in s.nodes:
            table = np.asarray(cpts[v])
            table = table if table.dtype in (np.float32, np.float64) else table.astype(float)
            if table.shape[0] != n:
                raise QueryError(f"CPT draws disagree in number: {v!r} has {table.shape[0]}, others {n}")
            shape = self._shape(n, [*s.parents[v], v])
            table = np.ascontiguousarray(np.moveaxis(table.reshape(n, *shape[:-1]), 0, -1))
            if v in do or v in evidence:  # v's axis is the one before the draws'
                onehot = np.zeros((s.card(v), 1), dtype=table.dtype)
                onehot[list(s.states[v]).index((do if v in do else evidence)[v])] = 1.0
                table = np.broadcast_to(onehot, shape) if v in do else table * onehot
            factors[v] = table
        dtype = np.result_type(*factors.values())
        potential = {}
        for k in range(len(self.cliques)):
            if plan["potential"][k] is None:
                potential[k] = np.ones(self._shape(n, self.cliques[k]), dtype=dtype)
                continue
            rest, expr = plan["potential"][k]
            extra = [np.ones(self._shape(n, rest)[:-1], dtype=dtype)] if rest else []
            potential[k] = expr(*(factors[v] for v in self._factors[k]), *extra)
        msg: dict[tuple[int, int], np.ndarray] = {}
        for k in reversed(self._order):  # upward: children before parents
            up = self._parent[k]
            if up is not None:
                msg[(k, up)] = _normalised(plan["up"][k](potential[k], *(msg[(c, k)] for c in self._children[k])),
                                           evidence)
        table = {}  # clique beliefs (unnormalised: each draw's scale is arbitrary) and separator shares
        for k in self._order:  # downward (Hugin): a clique's belief, then to each child its separator's share
            near, expr = plan["belief"][k]
            table[(k, None)] = belief = expr(potential[k], *(msg[(j, k)] for j in near))
            if self._parent[k] is None:  # a root's belief sums to P(evidence) up to the messages' scales
                _normalised(belief.reshape(-1, n).sum(axis=0, keepdims=True), evidence)
            for c in self._children[k]:
                sep = set(self._separator(k, c))
                share = belief.sum(axis=tuple(i for i, v in enumerate(self.cliques[k]) if v not in sep))
                table[(k, c)] = share
                # the belief holds the child's upward message as a factor: 0 there means 0 in the share
                up = msg[(c, k)]
                msg[(k, c)] = _normalised(np.divide(share, up, out=np.zeros_like(share), where=up > 0), evidence)
        out = {}
        for v, (key, scope) in self._read.items():
            t = table[key]
            axis = scope.index(v)
            before = int(np.prod(t.shape[:axis]))  # the axes before v and after it, each merged into one
            out[v] = _normalised(t.reshape(before, t.shape[axis], -1, n).sum(axis=(0, 2)), evidence).T
        return out


def _expression(equation: str, shapes):
    """A compiled contraction, its symbols renamed to ASCII letters where they fit (numpy's einsum takes only
    those, and opt_einsum would otherwise translate the equation on every call)."""
    used = list(dict.fromkeys(ch for ch in equation if ch not in ",->"))
    if len(used) <= 52:
        letters = dict(zip(used, "abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ", strict=False))
        equation = "".join(letters.get(ch, ch) for ch in equation)
    return opt_einsum.contract_expression(equation, *shapes)


def _normalised(table: np.ndarray, evidence) -> np.ndarray:
    """``table`` (draws on its last axis) scaled so that each draw sums to one; a draw summing to zero is
    impossible evidence."""
    n = table.shape[-1]
    total = table.reshape(-1, n).sum(axis=0)
    if not bool((total > 0).all()):
        bad = int((total <= 0).sum())
        raise QueryError(f"the evidence {evidence} has probability zero under {bad} of {n} CPT draws; the "
                         "posterior is undefined there. Drop or change the evidence.")
    return table / total
