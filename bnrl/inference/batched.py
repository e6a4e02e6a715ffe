"""Posterior and what-if queries for a whole batch of CPT sets in one tensor contraction.

Exact inference on one network is a sum of products of its CPT factors (eq. 6); for S posterior draws of
the CPTs the sum is the same with a leading batch axis, so one ``opt_einsum`` contraction (torch backend)
answers all S at once, where a per-draw loop would rebuild a pgmpy model and rerun variable elimination
S times. The steps follow variable elimination:

1. keep only the targets, evidence and interventions and their ancestors (other nodes are barren: they
   sum out to one); for ``do(X = x)`` first cut X's incoming arcs (the mutilated graph);
2. drop X's own CPT for every intervened X (X is fixed, not random) and slice every remaining factor at
   the observed or intervened states;
3. contract everything except the batch axis and the targets; normalise each draw.

Step 2 is the truncated factorisation P(v | do(x)) = prod_{i not in X} P(v_i | pa_i) evaluated at X = x,
the answer pgmpy gives on the mutilated network (:func:`bnrl.inference.exact.mutilate`; tests check both).
"""

from __future__ import annotations

from collections.abc import Hashable, Mapping

import networkx as nx
import opt_einsum

from bnrl.errors import QueryError
from bnrl.inference.exact import as_targets, check_assignment


def relevant_nodes(parents: Mapping[Hashable, list], targets, evidence, do) -> set:
    """Targets, evidence and interventions plus their ancestors in the graph with do-nodes' arcs cut."""
    g = nx.DiGraph()
    g.add_nodes_from(parents)
    g.add_edges_from((p, v) for v, ps in parents.items() if v not in do for p in ps)
    keep = set(targets) | set(evidence) | set(do)
    for v in list(keep):
        keep |= nx.ancestors(g, v)
    return keep


def batched_query(structure, cpts: Mapping, targets, evidence=None, do=None):
    """P(targets | evidence, do(interventions)) for each of S CPT sets.

    Parameters
    ----------
    structure : bnrl.models.cpt.CPTStructure
        Nodes, states and parents (each CPT's column order: the last parent varies fastest).
    cpts : dict
        ``node -> tensor (S, n_cols, card)``, rows summing to one (as
        :meth:`bnrl.models.cpt.CPTPosterior.posterior_samples` returns them), torch tensors or numpy arrays
        (the answer is of the same kind; only the nodes the query needs are read).
    targets, evidence, do
        As in :func:`bnrl.inference.query`.

    Returns
    -------
    torch.Tensor or numpy.ndarray
        Shape ``(S, card(t1), card(t2), ...)``; each draw's answer sums to one.
    """
    targets = as_targets(targets)
    evidence, do = dict(evidence or {}), dict(do or {})
    check_assignment(structure.nodes, structure.states, targets, evidence, do)
    fixed = {**evidence, **do}
    code = {v: list(structure.states[v]).index(s) for v, s in fixed.items()}
    axis = {v: k + 1 for k, v in enumerate(structure.nodes)}  # 0 is the batch axis
    keep = relevant_nodes(structure.parents, targets, evidence, do)
    operands: list = []
    n_draws = None
    for v in structure.nodes:
        if v not in keep or v in do:
            continue
        table = cpts[v]
        n_draws = table.shape[0] if n_draws is None else n_draws
        if table.shape[0] != n_draws:
            raise QueryError(f"CPT draws disagree in number: {v!r} has {table.shape[0]}, others {n_draws}")
        family = [*structure.parents[v], v]
        factor = table.reshape(n_draws, *[structure.card(u) for u in family])
        axes = [0]
        for u in family:
            if u in code:
                factor = factor[(slice(None),) * len(axes) + (code[u],)]
            else:
                axes.append(axis[u])
        operands += [factor, axes]
    out_axes = [0] + [axis[t] for t in targets]
    joint = opt_einsum.contract(*operands, out_axes)  # the backend follows the arrays (torch or numpy)
    total = joint.reshape(n_draws, -1).sum(1)
    if not bool((total > 0).all()):
        bad = int((total <= 0).sum())
        raise QueryError(f"the evidence {evidence} has probability zero under {bad} of {n_draws} CPT draws; "
                         "the posterior is undefined there. Drop or change the evidence.")
    return joint / total.reshape(n_draws, *([1] * len(targets)))
