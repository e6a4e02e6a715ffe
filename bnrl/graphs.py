"""Graph types, conversions, DAG checks and structure-learning metrics.

Conventions
-----------
* Adjacency matrices are read row -> column: ``A[i, j] != 0`` means the edge ``i -> j``. Any nonzero
  entry is an edge; when some entry is neither 0 nor 1 the array is *weighted* and every edge keeps its
  entry as the edge attribute ``weight``.
* Arrays get the node names ``nodes`` or, by default, ``"X0" .. "X{d-1}"``. DataFrames name their nodes
  by index and columns; graphs keep their own names. Node order is kept everywhere.
* The internal type is a plain :class:`networkx.DiGraph`. A CPDAG / PDAG undirected edge ``i - j`` is
  stored as **both** arcs ``i -> j`` and ``j -> i`` (the pgmpy :class:`~pgmpy.base.PDAG` convention), so
  a "bidirected pair" in a DiGraph always means "undirected". Self-loops are never allowed.
* Metrics compare an estimate ``est`` to the true DAG ``true`` pair by pair: each unordered pair
  ``{i, j}`` is in the truth one of *none*, ``i -> j``, ``j -> i`` and in the estimate one of *none*,
  ``i -> j``, ``j -> i``, *undirected*. Every predicted edge (an undirected one counts once) falls in
  exactly one class:

  - **true positive**: the pair has a true edge in the same direction; with ``undirected="lenient"``
    an undirected prediction on a true pair is also a true positive;
  - **reversed**: the pair has a true edge in the other direction; with ``undirected="strict"`` an
    undirected prediction on a true pair is counted here (an orientation error);
  - **extra**: the pair has no true edge.

  **missing** counts true edges whose pair has no predicted edge. Then ``SHD = extra + missing +
  reversed`` (a reversed edge counts once), ``false_positives = reversed + extra = nnz - TP``,
  ``TPR = TP / #true edges`` (1.0 when the truth has no edges), ``FDR = false_positives / nnz``
  (0.0 when nothing is predicted), ``precision = 1 - FDR`` and ``F1 = 2 P R / (P + R)`` (0.0 when both
  are 0). ``"lenient"`` reproduces NOTEARS ``count_accuracy`` / gCastle ``MetricsDAG``; the one
  difference is TPR on an edgeless truth, which NOTEARS reports as 0.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Hashable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import networkx as nx
import numpy as np
import pandas as pd

from bnrl.checks import check_int, check_probability
from bnrl.errors import CyclicGraphError, GraphError, NodeMismatchError
from bnrl.io import atomic_write_frame, atomic_write_text

if TYPE_CHECKING:
    from pgmpy.base import DAG, PDAG

GraphLike = np.ndarray | pd.DataFrame | nx.DiGraph
UndirectedMode = Literal["strict", "lenient"]

_ACCEPTED = (
    "a square numpy array, a square pandas DataFrame (index == columns), a networkx.DiGraph, "
    "a pgmpy DAG / DiscreteBayesianNetwork or a pgmpy PDAG"
)


def _is_pdag(graph) -> bool:
    """Whether ``graph`` is a pgmpy PDAG (without importing pgmpy: if it is not imported, nothing is one)."""
    base = sys.modules.get("pgmpy.base")
    return base is not None and isinstance(graph, base.PDAG)


def _check_nodes(expected: Sequence[Hashable], actual: Sequence[Hashable], what: str) -> None:
    """Raise NodeMismatchError unless ``expected`` and ``actual`` hold the same nodes."""
    missing = [n for n in expected if n not in set(actual)]
    extra = [n for n in actual if n not in set(expected)]
    if missing or extra:
        raise NodeMismatchError(
            f"{what} do not name the same nodes: missing {missing}, extra {extra}; "
            "pass graphs over exactly the same variables"
        )


def _from_matrix(values: np.ndarray, nodes: Sequence[Hashable] | None) -> nx.DiGraph:
    if values.ndim != 2 or values.shape[0] != values.shape[1]:
        raise GraphError(f"an adjacency matrix must be square, got shape {values.shape}")
    if values.dtype.kind not in "biuf":
        raise GraphError(f"an adjacency matrix must be numeric or boolean, got dtype {values.dtype}")
    if not np.isfinite(values).all():
        raise GraphError("the adjacency matrix holds NaN or inf; use 0 for 'no edge'")
    names = list(nodes) if nodes is not None else [f"X{i}" for i in range(values.shape[0])]
    if len(names) != values.shape[0] or len(set(names)) != len(names):
        raise GraphError(f"need {values.shape[0]} distinct node names, got {names}")
    if np.any(np.diag(values) != 0):
        loops = [names[i] for i in np.flatnonzero(np.diag(values))]
        raise GraphError(f"self-loops are not allowed in a BN: {loops}; set the diagonal to 0")
    weighted = values.dtype.kind != "b" and not np.isin(values, (0, 1)).all()
    g = nx.DiGraph()
    g.add_nodes_from(names)
    for i, j in zip(*np.nonzero(values), strict=True):
        attrs = {"weight": values[i, j].item()} if weighted else {}
        g.add_edge(names[i], names[j], **attrs)
    return g


def to_digraph(graph: GraphLike, nodes: Sequence[Hashable] | None = None) -> nx.DiGraph:
    """Convert any accepted graph type to a new plain :class:`networkx.DiGraph`.

    Parameters
    ----------
    graph
        A square numpy array (``A[i, j] != 0`` means ``i -> j``), a square DataFrame whose index and
        columns name the same nodes, a ``networkx.DiGraph``, a pgmpy ``DAG`` /
        ``DiscreteBayesianNetwork`` or a pgmpy ``PDAG`` (undirected edges become both arcs).
    nodes
        Node names for an array (default ``"X0" .. "X{d-1}"``); for other types, the node order to
        use, which must be exactly the graph's node set.

    Raises
    ------
    GraphError
        Non-square or non-finite matrix, self-loops or an unsupported type (NodeMismatchError: DataFrame
        index and columns, or ``nodes`` and the graph, name different nodes).

    Examples
    --------
    >>> g = to_digraph(np.array([[0, 1], [0, 0]]), nodes=["a", "b"])
    >>> list(g.edges)
    [('a', 'b')]
    """
    if isinstance(graph, np.ndarray):
        return _from_matrix(graph, nodes)
    if isinstance(graph, pd.DataFrame):
        index, columns = list(graph.index), list(graph.columns)
        if graph.index.has_duplicates or graph.columns.has_duplicates:
            raise GraphError("the DataFrame's index and columns must not repeat a node name")
        _check_nodes(index, columns, "the DataFrame's index and columns")
        g = _from_matrix(graph.loc[index, index].to_numpy(), index)
    elif isinstance(graph, nx.DiGraph) and not graph.is_multigraph():
        g = nx.DiGraph()
        g.add_nodes_from(graph.nodes)
        for u, v, data in graph.edges(data=True):
            g.add_edge(u, v, **{k: x for k, x in data.items() if not (k == "weight" and x is None)})
        if _is_pdag(graph):  # PDAG stores undirected edges as both arcs; make sure of it
            g.add_edges_from(e for u, v in graph.undirected_edges for e in ((u, v), (v, u)))
        loops = list(nx.nodes_with_selfloops(g))
        if loops:
            raise GraphError(f"self-loops are not allowed in a BN: {loops}; remove those edges")
    else:
        raise GraphError(f"unsupported graph type {type(graph).__name__}; expected {_ACCEPTED}")
    if nodes is None:
        return g
    _check_nodes(list(nodes), list(g.nodes), "the given nodes and the graph")
    out = nx.DiGraph()
    out.add_nodes_from(nodes)
    out.add_edges_from(g.edges(data=True))
    return out


def to_adjacency(
    graph: GraphLike, nodes: Sequence[Hashable] | None = None, weight: str | None = None
) -> pd.DataFrame:
    """Square adjacency DataFrame (row -> column), indexed and columned by node name.

    Entries are 0/1 integers, or with ``weight="weight"`` the edges' weights as floats (1.0 where an
    edge has none). Rows follow ``nodes`` (exactly the graph's node set) or the graph's own order.

    Examples
    --------
    >>> to_adjacency(np.array([[0, 1], [0, 0]]), nodes=["a", "b"]).to_numpy().tolist()
    [[0, 1], [0, 0]]
    """
    g = to_digraph(graph, nodes if isinstance(graph, np.ndarray) else None)
    order = list(nodes) if nodes is not None else list(g.nodes)
    _check_nodes(order, list(g.nodes), "the given nodes and the graph")
    mat = nx.to_numpy_array(g, nodelist=order, weight=weight, nonedge=0.0)
    if weight is None:
        mat = mat.astype(int)
    return pd.DataFrame(mat, index=pd.Index(order), columns=pd.Index(order))


def _undirected_pairs(g: nx.DiGraph) -> list[tuple[Hashable, Hashable]]:
    """Each bidirected (undirected) pair once, as ``(u, v)`` in edge order."""
    seen: set[frozenset] = set()
    pairs = []
    for u, v in g.edges:
        if g.has_edge(v, u) and frozenset((u, v)) not in seen:
            seen.add(frozenset((u, v)))
            pairs.append((u, v))
    return pairs


def is_dag(graph: GraphLike) -> bool:
    """True when ``graph`` has no directed cycle (an undirected pair counts as a 2-cycle).

    Examples
    --------
    >>> is_dag(np.array([[0, 1], [0, 0]]))
    True
    """
    return nx.is_directed_acyclic_graph(to_digraph(graph))


def check_dag(graph: GraphLike, name: str = "graph") -> nx.DiGraph:
    """Return ``graph`` as a DiGraph, or raise :class:`CyclicGraphError` naming a cycle and the fix."""
    g = to_digraph(graph)
    if nx.is_directed_acyclic_graph(g):
        return g
    und = _undirected_pairs(g)
    if und:
        shown = ", ".join(f"{u} - {v}" for u, v in und[:5])
        raise CyclicGraphError(
            f"{name} has {len(und)} undirected (bidirected) edge(s): {shown}; "
            "orient them first (keep one arc of each pair, e.g. via a PDAG-to-DAG extension)"
        )
    cycle = [u for u, _ in nx.find_cycle(g)]
    path = " -> ".join(str(n) for n in [*cycle, cycle[0]])
    raise CyclicGraphError(
        f"{name} is not acyclic: it has the directed cycle {path}; remove or reverse one of its edges"
    )


def to_pgmpy_dag(graph: GraphLike) -> DAG:
    """Convert to a pgmpy :class:`~pgmpy.base.DAG`, keeping node order and weights.

    Raises :class:`CyclicGraphError` if ``graph`` has a cycle or undirected (bidirected) pairs.

    Examples
    --------
    >>> sorted(to_pgmpy_dag(np.array([[0, 1], [0, 0]])).edges())
    [('X0', 'X1')]
    """
    g = check_dag(graph)
    from pgmpy.base import DAG

    dag = DAG()
    dag.add_nodes_from(g.nodes)
    for u, v, data in g.edges(data=True):
        dag.add_edge(u, v, weight=data.get("weight"))
    return dag


def to_pgmpy_pdag(graph: GraphLike) -> PDAG:
    """Convert to a pgmpy :class:`~pgmpy.base.PDAG`; bidirected pairs become undirected edges.

    Examples
    --------
    >>> to_pgmpy_pdag(np.array([[0, 1], [1, 0]])).undirected_edges
    {('X0', 'X1')}
    """
    g = to_digraph(graph)
    und = _undirected_pairs(g)
    und_set = {frozenset(p) for p in und}
    from pgmpy.base import PDAG

    pdag = PDAG()
    pdag.add_nodes_from(g.nodes)
    pdag.add_edges_from(g.edges)
    pdag.directed_edges = {(u, v) for u, v in g.edges if frozenset((u, v)) not in und_set}
    pdag.undirected_edges = set(und)
    return pdag


def structure_metrics(
    est: GraphLike, true: GraphLike, undirected: UndirectedMode = "strict"
) -> dict[str, Any]:
    """Compare an estimated graph with the true DAG (see the module docstring for every definition).

    Parameters
    ----------
    est
        Estimated DAG, CPDAG or PDAG (undirected edges as both arcs), any accepted type.
    true
        The true DAG over the same nodes.
    undirected
        ``"strict"``: an undirected prediction on a true edge is an orientation error (``reversed``,
        SHD +1); ``"lenient"``: it is a true positive (NOTEARS / gCastle convention).

    Returns
    -------
    dict
        ``shd, tpr, fdr, f1, precision, nnz, true_positives, false_positives, reversed, missing, extra``.

    Examples
    --------
    >>> truth = np.array([[0, 1], [0, 0]])
    >>> structure_metrics(truth.T, truth)["reversed"]
    1
    """
    if undirected not in ("strict", "lenient"):
        raise GraphError(f"undirected must be 'strict' or 'lenient', got {undirected!r}")
    t = check_dag(true, name="true")
    e = to_digraph(est)
    _check_nodes(list(t.nodes), list(e.nodes), "est and true")
    true_edges = set(t.edges)
    true_pairs = {frozenset(x) for x in true_edges}
    und = {frozenset(p) for p in _undirected_pairs(e)}
    tp = rev = extra = 0
    for pair in und:
        if pair not in true_pairs:
            extra += 1
        elif undirected == "lenient":
            tp += 1
        else:
            rev += 1
    for u, v in e.edges:
        if frozenset((u, v)) in und:
            continue
        if (u, v) in true_edges:
            tp += 1
        elif (v, u) in true_edges:
            rev += 1
        else:
            extra += 1
    missing = len(true_pairs - {frozenset(x) for x in e.edges})
    nnz = tp + rev + extra
    tpr = tp / len(true_edges) if true_edges else 1.0
    fdr = (nnz - tp) / nnz if nnz else 0.0
    precision = 1.0 - fdr
    f1 = 2 * precision * tpr / (precision + tpr) if precision + tpr > 0 else 0.0
    return {
        "shd": extra + missing + rev,
        "tpr": float(tpr),
        "fdr": float(fdr),
        "f1": float(f1),
        "precision": float(precision),
        "nnz": nnz,
        "true_positives": tp,
        "false_positives": nnz - tp,
        "reversed": rev,
        "missing": missing,
        "extra": extra,
    }


def shd(est: GraphLike, true: GraphLike, undirected: UndirectedMode = "strict") -> int:
    """Structural Hamming distance: pairs whose edge state differs (extra, missing, reversed: 1 each).

    Examples
    --------
    >>> truth = np.array([[0, 1, 0], [0, 0, 1], [0, 0, 0]])
    >>> shd(np.zeros((3, 3)), truth)
    2
    """
    return structure_metrics(est, true, undirected)["shd"]


def metrics_frame(
    results: Mapping[str, GraphLike], true: GraphLike, undirected: UndirectedMode = "strict"
) -> pd.DataFrame:
    """One row of :func:`structure_metrics` per method name in ``results``.

    Examples
    --------
    >>> truth = np.array([[0, 1], [0, 0]])
    >>> metrics_frame({"exact": truth, "empty": np.zeros((2, 2))}, truth)["shd"].tolist()
    [0, 1]
    """
    rows = {name: structure_metrics(est, true, undirected) for name, est in results.items()}
    frame = pd.DataFrame.from_dict(rows, orient="index")
    frame.index.name = "method"
    return frame


def random_dag(
    d: int,
    edge_prob: float,
    seed: int | np.random.Generator | None = None,
    nodes: Sequence[Hashable] | None = None,
) -> nx.DiGraph:
    """Random DAG: strictly upper-triangular Bernoulli(``edge_prob``) edges, then a random node permutation.

    This is the Sec. 4.2 graph model; each of the ``d (d - 1) / 2`` pairs has an edge with probability
    ``edge_prob``. Uses ``numpy.random.default_rng(seed)``.

    Examples
    --------
    >>> g = random_dag(5, 0.5, seed=0)
    >>> is_dag(g), g.number_of_nodes()
    (True, 5)
    """
    d = check_int("d", d, minimum=1, error=GraphError)
    edge_prob = check_probability("edge_prob", edge_prob, error=GraphError)
    rng = np.random.default_rng(seed)
    upper = np.triu(rng.random((d, d)) < edge_prob, k=1)
    perm = rng.permutation(d)
    return to_digraph(upper[np.ix_(perm, perm)].astype(int), nodes)


# ----------------------------------------------------------------------------------------------------------
# files
# ----------------------------------------------------------------------------------------------------------
def write_graph(graph: GraphLike, path) -> Path:
    """Write a graph as networkx node-link JSON (``.json``) or a 0/1 adjacency CSV (``.csv``), atomically."""
    path = Path(path)
    g = to_digraph(graph)
    if path.suffix == ".json":
        data = nx.node_link_data(g, edges="edges")
        return atomic_write_text(path, json.dumps(data, indent=1, default=str))
    if path.suffix == ".csv":
        return atomic_write_frame(to_adjacency(g), path)
    raise GraphError(f"cannot write {path.name}: use a .json (node-link) or .csv (adjacency) file name")


def read_graph(path) -> nx.DiGraph:
    """Read a graph written by :func:`write_graph` (node-link ``.json``, its arcs under ``edges`` or, as networkx
    before 3.4 and D3 write them, ``links``; or an adjacency ``.csv``)."""
    path = Path(path)
    if not path.is_file():
        raise GraphError(f"{path}: no such graph file")
    try:
        if path.suffix == ".json":
            doc = json.loads(path.read_text())
            # networkx >= 3.4 writes the arcs under "edges"; older networkx, D3 and other tools under "links"
            key = "links" if isinstance(doc, dict) and "links" in doc and "edges" not in doc else "edges"
            if isinstance(doc, dict) and key not in doc:
                raise GraphError(f"{path}: node-link JSON without an 'edges' or 'links' list; write the arcs as "
                                 '"edges": [{"source": ..., "target": ...}, ...]')
            return to_digraph(nx.node_link_graph(doc, directed=True, edges=key))
        if path.suffix == ".csv":
            frame = pd.read_csv(path, index_col=0)
            frame.index = frame.index.astype(str)
            frame.columns = frame.columns.astype(str)
            return to_digraph(frame)
    except (ValueError, KeyError, TypeError, nx.NetworkXError) as err:
        if isinstance(err, GraphError):
            raise
        raise GraphError(f"{path}: not a readable graph ({err}); write it as node-link JSON or an adjacency CSV") from None
    raise GraphError(f"cannot read {path.name}: use a .json (node-link) or .csv (adjacency) file")


# --- Markov equivalence: the CPDAG of a DAG and its members -------------------------------------------------
#: Subproblems (vertex sets of a chain component's pieces) the exact member count may memoize per component;
#: above it the component's member is drawn by the approximate sampler (see :func:`sample_markov_equivalent`).
MEC_EXACT_BUDGET = 20_000


class _TooLarge(Exception):
    """The exact count of a chain component's orientations ran past :data:`MEC_EXACT_BUDGET`."""


def cpdag(dag: GraphLike) -> nx.DiGraph:
    """The CPDAG (essential graph) of a DAG, its undirected edges as both arcs (the module's convention):
    pgmpy's :meth:`~pgmpy.base.DAG.to_pdag` (Chickering 2002, the compelled-edge labelling). Two DAGs are
    Markov equivalent exactly when their CPDAGs are equal (Verma & Pearl 1990; Andersson, Madigan & Perlman
    1997)."""
    g = check_dag(dag)
    from pgmpy.base import DAG

    pg = DAG()
    pg.add_nodes_from(g.nodes)
    pg.add_edges_from(g.edges)
    p = pg.to_pdag()
    out = nx.DiGraph()
    out.add_nodes_from(g.nodes)
    out.add_edges_from(p.directed_edges)
    out.add_edges_from(p.undirected_edges)
    out.add_edges_from((v, u) for u, v in p.undirected_edges)
    return out


def _meek_closure(adj: Mapping, arcs: set) -> set:
    """Meek's rules R1-R4 (Meek 1995) inside one chain component: ``adj`` its undirected adjacency
    (vertex -> set), ``arcs`` the arcs oriented so far (a set of ``(u, v)``); returns every arc they force."""
    arcs = set(arcs)

    def undirected(a, b):
        return (a, b) not in arcs and (b, a) not in arcs

    changed = True
    while changed:
        changed = False
        for a in adj:
            for b in adj[a]:
                if not undirected(a, b):
                    continue
                force = False
                # R1: c -> a - b, c not adjacent to b  =>  a -> b
                if any((c, a) in arcs and b not in adj[c] for c in adj[a] if c != b):
                    force = True
                # R2: a -> c -> b, a - b  =>  a -> b
                elif any((a, c) in arcs and (c, b) in arcs for c in adj[a] & adj[b]):
                    force = True
                else:
                    common = [c for c in adj[a] & adj[b] if undirected(a, c)]
                    # R3: a - c -> b, a - e -> b, c and e not adjacent  =>  a -> b
                    into_b = [c for c in common if (c, b) in arcs]
                    if any(e not in adj[c] for i, c in enumerate(into_b) for e in into_b[i + 1:]):
                        force = True
                    # R4: a - c (or adjacent), c -> e -> b... written as e -> c -> b with a - e, a adj c,
                    # e not adjacent to b  =>  a -> b
                    elif any((e, c) in arcs and (c, b) in arcs and undirected(a, e) and b not in adj[e]
                             for c in adj[a] & adj[b] for e in adj[a] & adj[c] if e != b):
                        force = True
                if force:
                    arcs.add((a, b))
                    changed = True
    return arcs


def _rooted(adj: Mapping, nodes: frozenset, root) -> tuple[set, list[frozenset]]:
    """Orient a chain component (chordal, connected) with ``root`` as its one source: every edge at the root
    out of it, closed under Meek's rules. Returns the forced arcs and the pieces left undirected (each again a
    connected chordal graph; He, Jia & Yu 2015, JMLR 16:2589, Theorem 6)."""
    sub = {v: adj[v] & nodes for v in nodes}
    arcs = _meek_closure(sub, {(root, v) for v in sub[root]})
    und = nx.Graph()
    und.add_nodes_from(nodes)
    und.add_edges_from((a, b) for a in sub for b in sub[a] if (a, b) not in arcs and (b, a) not in arcs)
    return arcs, [frozenset(c) for c in nx.connected_components(und) if len(c) > 1]


def _count(adj: Mapping, nodes: frozenset, order: Mapping, memo: dict) -> int:
    """The number of acyclic moral orientations of a chain component: the sum over its vertices of those with
    that vertex as the source (He, Jia & Yu 2015, Theorem 4), memoized on the pieces' vertex sets."""
    if len(nodes) == 1:
        return 1
    if nodes in memo:
        return memo[nodes]
    if len(memo) >= MEC_EXACT_BUDGET:
        raise _TooLarge
    total = 0
    for v in sorted(nodes, key=order.__getitem__):
        _, pieces = _rooted(adj, nodes, v)
        size = 1
        for p in pieces:
            size *= _count(adj, p, order, memo)
        total += size
    memo[nodes] = total
    return total


def _orient(adj: Mapping, nodes: frozenset, order: Mapping, memo: dict | None, rng: np.random.Generator) -> set:
    """One orientation of a chain component: the source drawn with probability proportional to its number of
    orientations (uniform over them, exact, when ``memo`` is a dict), or uniformly (``memo`` None: the
    approximate sampler), then each piece left undirected the same way."""
    if len(nodes) == 1:
        return set()
    roots = sorted(nodes, key=order.__getitem__)
    if memo is None:
        root = roots[int(rng.integers(len(roots)))]
    else:
        weights = []
        for v in roots:
            size = 1
            for p in _rooted(adj, nodes, v)[1]:
                size *= _count(adj, p, order, memo)
            weights.append(size)
        total = sum(weights)
        pick, acc = int(rng.integers(total)) if total < 2**63 else int(rng.random() * total), 0
        for v, w in zip(roots, weights, strict=True):
            acc += w
            if pick < acc:
                root = v
                break
    arcs, pieces = _rooted(adj, nodes, root)
    for p in pieces:
        arcs |= _orient(adj, p, order, memo, rng)
    return {(a, b) for a, b in arcs if a in nodes and b in nodes}


def _components(pdag: nx.DiGraph) -> tuple[list[tuple], dict, list[frozenset]]:
    """A CPDAG's directed arcs, its undirected adjacency and its chain components (more than one vertex)."""
    directed = [(u, v) for u, v in pdag.edges if not pdag.has_edge(v, u)]
    adj: dict = {v: set() for v in pdag.nodes}
    for u, v in pdag.edges:
        if pdag.has_edge(v, u):
            adj[u].add(v)
    und = nx.Graph()
    und.add_nodes_from(pdag.nodes)
    und.add_edges_from((u, v) for u in adj for v in adj[u])
    comps = [frozenset(c) for c in nx.connected_components(und) if len(c) > 1]
    return directed, adj, comps


def markov_equivalence_size(dag: GraphLike) -> int | None:
    """How many DAGs are Markov equivalent to ``dag`` (the size of its class): the product over the CPDAG's
    chain components of their numbers of acyclic moral orientations (Andersson, Madigan & Perlman 1997;
    counted by He, Jia & Yu 2015's root recursion). ``None`` when a component's count runs past
    :data:`MEC_EXACT_BUDGET` subproblems."""
    _, adj, comps = _components(cpdag(dag))
    order = {v: i for i, v in enumerate(to_digraph(dag).nodes)}
    size = 1
    try:
        for c in comps:
            size *= _count(adj, c, order, {})
    except _TooLarge:
        return None
    return size


def sample_markov_equivalent(dag: GraphLike, seed=0) -> nx.DiGraph:
    """A DAG drawn uniformly at random from the Markov equivalence class of ``dag`` (same skeleton, same
    v-structures; Verma & Pearl 1990), seeded: ``seed`` is anything :func:`numpy.random.default_rng` takes.

    Why: Markov-equivalent DAGs fit a Gaussian (or multinomial) table equally under a score-equivalent score,
    so a search returns the one member its path reaches, while a do() answer differs between members. A
    uniform structure prior gives every member of a class the same posterior weight; IDA (Maathuis, Kalisch &
    Buehlmann 2009, Ann. Stat. 37:3133) averages an effect over them. The member is the CPDAG's compelled
    arcs (:func:`cpdag`) plus one acyclic moral orientation of each chain component, drawn independently
    (Andersson et al. 1997): the component's source vertex with probability proportional to the number of
    orientations having it as source, then the pieces left undirected likewise (the root recursion of He,
    Jia & Yu 2015, JMLR 16:2589 — exact and uniform; Wienoebst, Bannach & Liskiewicz 2023 give a
    polynomial-time sampler, the ``cliquepicking`` package, which bnrl does not depend on). A component whose
    count runs past :data:`MEC_EXACT_BUDGET` subproblems is oriented from uniformly drawn sources instead: still
    a member of the class, but not exactly uniform."""
    g = check_dag(dag)
    rng = np.random.default_rng(seed)
    directed, adj, comps = _components(cpdag(g))
    order = {v: i for i, v in enumerate(g.nodes)}
    out = nx.DiGraph()
    out.add_nodes_from(g.nodes)
    out.add_edges_from(directed)
    for c in sorted(comps, key=lambda s: min(order[v] for v in s)):
        state = rng.bit_generator.state
        try:
            arcs = _orient(adj, c, order, {}, rng)
        except _TooLarge:
            rng.bit_generator.state = state
            arcs = _orient(adj, c, order, None, rng)
        out.add_edges_from(arcs)
    return out
