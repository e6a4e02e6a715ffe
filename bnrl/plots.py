"""Matplotlib figures used by the notebooks and the report. Each function returns the ``Axes`` it drew on."""

from __future__ import annotations

from collections.abc import Mapping

import matplotlib.pyplot as plt
import networkx as nx
import numpy as np
import pandas as pd

from bnrl.errors import ConfigError, QueryError
from bnrl.graphs import to_digraph


def _axes(ax=None, figsize=(5, 3)):
    if ax is None:
        _, ax = plt.subplots(figsize=figsize)
    return ax


def plot_distribution(dist: pd.Series, ax=None, title: str | None = None, color: str = "C0"):
    """Bar plot of one discrete distribution (e.g. the Series that :func:`bnrl.inference.query` returns)."""
    ax = _axes(ax)
    labels = [" / ".join(map(str, k)) if isinstance(k, tuple) else str(k) for k in dist.index]
    ax.bar(labels, dist.to_numpy(dtype=float), color=color)
    for x, v in enumerate(dist.to_numpy(dtype=float)):
        ax.text(x, v, f"{v:.3f}", ha="center", va="bottom", fontsize=8)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("probability")
    ax.set_xlabel(" / ".join(map(str, dist.index.names)) if dist.index.names[0] is not None else "state")
    if title:
        ax.set_title(title)
    return ax


def plot_distributions(dists: Mapping[str, pd.Series], ax=None, title: str | None = None):
    """Grouped bars comparing several distributions over the same states (e.g. prior, posterior, do)."""
    ax = _axes(ax, figsize=(6, 3))
    names = list(dists)
    states = list(next(iter(dists.values())).index)
    width = 0.8 / max(len(names), 1)
    x = np.arange(len(states))
    for k, name in enumerate(names):
        vals = dists[name].reindex(states).to_numpy(dtype=float)
        ax.bar(x + (k - (len(names) - 1) / 2) * width, vals, width, label=name, color=f"C{k}")
    ax.set_xticks(x, [str(s) for s in states])
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("probability")
    ax.legend(fontsize=8)
    if title:
        ax.set_title(title)
    return ax


def draw_network(graph, ax=None, title: str | None = None, highlight: set | None = None):
    """Draw a DAG (networkx, pgmpy or anything :func:`bnrl.graphs.to_digraph` accepts) in layered layout."""
    g = to_digraph(graph)
    ax = _axes(ax, figsize=(5, 3.5))
    try:
        for layer, nodes in enumerate(nx.topological_generations(g)):
            for n in nodes:
                g.nodes[n]["layer"] = layer
        pos = nx.multipartite_layout(g, subset_key="layer", align="horizontal")
        pos = {n: (x, -y) for n, (x, y) in pos.items()}
    except nx.NetworkXUnfeasible:
        pos = nx.spring_layout(g, seed=0)
    colors = ["C3" if highlight and n in highlight else "C0" for n in g.nodes]
    nx.draw_networkx(g, pos=pos, ax=ax, node_color=colors, node_size=900, font_size=8, font_color="white",
                     arrowsize=15)
    ax.set_axis_off()
    if title:
        ax.set_title(title)
    return ax


def draw_arc_strength(graph, arcs: pd.DataFrame, ax=None, title: str | None = None, min_strength: float = 0.1):
    """The learnt DAG ``graph`` in layered layout with every arc of a structure bootstrap drawn at opacity =
    its strength (``arcs``: ``source, target, strength, direction``, as
    :func:`bnrl.structure.bootstrap.arc_strength` returns; bnlearn's ``strength.plot`` idea): arcs of the
    learnt DAG solid, arcs it lacks dashed, each labelled with its strength; arcs below ``min_strength`` are
    left out."""
    g = to_digraph(graph)
    need = {"source", "target", "strength"}
    if not isinstance(arcs, pd.DataFrame) or not need <= set(arcs.columns):
        raise ConfigError(f"arcs must be a frame with columns {sorted(need)} (bnrl.structure.bootstrap.arc_strength)")
    ax = _axes(ax, figsize=(7, 5))
    try:
        for layer, nodes in enumerate(nx.topological_generations(g)):
            for n in nodes:
                g.nodes[n]["layer"] = layer
        pos = {n: (x, -y) for n, (x, y) in nx.multipartite_layout(g, subset_key="layer", align="horizontal").items()}
    except nx.NetworkXUnfeasible:
        pos = nx.spring_layout(g, seed=0)
    nx.draw_networkx_nodes(g, pos, ax=ax, node_color="C0", node_size=500)
    nx.draw_networkx_labels(g, pos, ax=ax, font_size=6, font_color="white")
    shown = arcs[arcs["strength"] >= min_strength]
    for r in shown.itertuples():
        u, v = r.source, r.target
        learnt = g.has_edge(u, v) or g.has_edge(v, u)
        edge = (u, v) if not g.has_edge(v, u) else (v, u)
        nx.draw_networkx_edges(g, pos, ax=ax, edgelist=[edge], alpha=float(min(max(r.strength, 0.0), 1.0)),
                               style="solid" if learnt else "dashed", width=2, arrowsize=12, node_size=500,
                               edge_color="k")
    nx.draw_networkx_edge_labels(g, pos, ax=ax, font_size=5,
                                 edge_labels={(r.source, r.target): f"{r.strength:.2f}" for r in shown.itertuples()
                                              if r.source in pos and r.target in pos})
    ax.set_axis_off()
    ax.set_title(title or "arc strength (opacity): solid = in the learnt DAG, dashed = not")
    return ax


def plot_interval_answer(answer: pd.DataFrame, ax=None, title: str | None = None, color: str = "C0"):
    """Bars of a posterior query's mean with its credible interval (the frame ``posterior_query`` returns)."""
    ax = _axes(ax)
    labels = [" / ".join(map(str, k)) if isinstance(k, tuple) else str(k) for k in answer.index]
    mean = answer["mean"].to_numpy(dtype=float)
    err = np.vstack([mean - answer["lower"].to_numpy(dtype=float), answer["upper"].to_numpy(dtype=float) - mean])
    ax.bar(labels, mean, color=color, alpha=0.7, yerr=np.clip(err, 0, None), capsize=6)
    ax.scatter(labels, answer["point"].to_numpy(dtype=float), color="k", marker="_", s=300, zorder=3,
               label="posterior-mean network")
    level = answer.attrs.get("level")
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("probability" + (f" ({level:.0%} interval)" if level else ""))
    ax.legend(fontsize=7)
    if title:
        ax.set_title(title)
    return ax


def draw_scored_arcs(graph, arc_scores: pd.DataFrame, ax=None, title: str | None = None, cmap: str = "coolwarm_r",
                     label: str = "ensemble score (+: as drawn, -: inverse)"):
    """Draw a DAG with each arc coloured by its direction-ensemble score (``parent, child, score`` columns):
    blue = direction supported, red = judged inverse, pale = weak; ``label`` names the colour bar (any signed
    arc score, e.g. a regression coefficient). Returns the Axes."""
    g = to_digraph(graph)
    ax = _axes(ax, figsize=(6, 4.5))
    scores = {(r.parent, r.child): float(r.score) for r in arc_scores.itertuples()}
    edges = list(g.edges())
    values = np.array([scores.get(e, 0.0) for e in edges])
    lim = float(np.abs(values).max()) if len(values) else 1.0
    pos = nx.circular_layout(g)
    nx.draw_networkx_nodes(g, pos, ax=ax, node_color="0.85", node_size=600)
    nx.draw_networkx_labels(g, pos, ax=ax, font_size=8)
    art = nx.draw_networkx_edges(g, pos, ax=ax, edgelist=edges, edge_color=values, edge_cmap=plt.get_cmap(cmap),
                                 edge_vmin=-lim, edge_vmax=lim, width=2, arrowsize=14, node_size=600)
    if edges:
        sm = plt.cm.ScalarMappable(cmap=cmap, norm=plt.Normalize(-lim, lim))
        plt.colorbar(sm, ax=ax, label=label)
    del art
    ax.set_axis_off()
    if title:
        ax.set_title(title)
    return ax


def save_gif(frames, path, fps: int = 10):
    """Write RGB frames (H x W x 3 uint8 arrays, e.g. an environment's ``render()``) as an animated GIF."""
    from PIL import Image

    if not frames:
        raise ConfigError("no frames to write: the rollout recorded none (render_mode must be 'rgb_array')")
    images = [Image.fromarray(np.asarray(f, dtype=np.uint8)) for f in frames]
    from pathlib import Path

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:], duration=int(1000 / fps), loop=0)
    tmp.replace(path)
    return path


def plot_rollout(positions: pd.DataFrame, steps=None, axes=None, title: str | None = None):
    """Snapshots of a recorded episode (:func:`bnrl.envs.mpe.record_rollout`): agents and landmarks as large
    markers (their true radii, a few hundredths of the arena, would be invisible; the legend gives them), each
    agent's trail so far, and the team's reward at that step. Returns the Axes."""
    from matplotlib.lines import Line2D

    last = int(positions["step"].max())
    steps = list(steps) if steps is not None else sorted({0, last // 3, 2 * last // 3, last})
    if axes is None:
        _, axes = plt.subplots(1, len(steps), figsize=(3.6 * len(steps), 3.8))
    axes = np.atleast_1d(axes)
    pad = 0.25
    lo = min(positions.x.min(), positions.y.min()) - pad
    hi = max(positions.x.max(), positions.y.max()) + pad
    agents = positions[positions.kind == "agent"]
    landmarks = positions[positions.kind == "landmark"]
    for ax, step in zip(axes, steps, strict=True):
        now = positions[positions.step == step]
        marks = now[now.kind == "landmark"]
        ax.scatter(marks.x, marks.y, s=260, marker="X", color="0.45", edgecolor="black", lw=0.8, zorder=2)
        for i, trail in agents[agents.step <= step].groupby("index"):
            ax.plot(trail.x, trail.y, color=f"C{i}", lw=1.5, alpha=0.7, zorder=1)
        for row in now[now.kind == "agent"].itertuples():
            ax.scatter([row.x], [row.y], s=220, color=f"C{row.index}", edgecolor="black", lw=0.8, zorder=3)
        reward = now["reward"].iloc[0]
        ax.set_title(f"step {step}" + ("" if np.isnan(reward) else f", team reward {reward:.2f}"), fontsize=10)
        ax.set_xlim(lo, hi)
        ax.set_ylim(lo, hi)
        ax.set_aspect("equal")
        ax.tick_params(labelsize=7)
    n_agents = agents["index"].nunique()
    handles = [Line2D([], [], marker="o", ls="", markersize=12, markerfacecolor=f"C{i}", markeredgecolor="black",
                      label=f"agent {i}") for i in range(n_agents)]
    handles += [Line2D([], [], marker="X", ls="", markersize=12, markerfacecolor="0.45", markeredgecolor="black",
                       label="landmark"), Line2D([], [], color="0.3", lw=1.5, label="trail so far")]
    sizes = (f"true radii: agent {agents['size'].iloc[0]:g}, landmark {landmarks['size'].iloc[0]:g}"
             if len(landmarks) else f"true radius: agent {agents['size'].iloc[0]:g}")
    axes[-1].legend(handles=handles, loc="center left", bbox_to_anchor=(1.02, 0.5), fontsize=9, title=sizes,
                    title_fontsize=8)
    if title:
        axes[0].figure.suptitle(title)
    return axes


def plot_cpt(posterior, node, ax=None, level: float = 0.9):
    """Prior and posterior credible interval (error bars) and mean of every CPT entry of ``node``.

    ``posterior`` is a fitted :class:`~bnrl.models.cpt.CPTPosterior` (also reachable as
    ``posterior.plot_cpt(node)``); the intervals are its :meth:`~bnrl.models.cpt.CPTPosterior.credible_intervals`
    at ``level``. Raises :class:`~bnrl.errors.QueryError` for a node the network lacks.
    """
    table = posterior.credible_intervals(level)
    nodes = list(dict.fromkeys(table["node"]))
    if node not in nodes:
        raise QueryError(f"unknown node {node!r}; the network has {nodes}")
    table = table[table["node"] == node].reset_index(drop=True)
    ax = _axes(ax, figsize=(max(4.0, 0.6 * len(table) + 1.5), 3.5))
    x = np.arange(len(table), dtype=float)
    for offset, prefix, label, color in ((-0.15, "prior_", "prior", "0.6"), (0.15, "", "posterior", "C0")):
        mean = table[f"{prefix}mean"].to_numpy()
        err = np.vstack([mean - table[f"{prefix}lower"].to_numpy(), table[f"{prefix}upper"].to_numpy() - mean])
        ax.errorbar(x + offset, mean, yerr=np.clip(err, 0, None), fmt="o", color=color, capsize=3,
                    label=f"{label} mean, {level:.0%} interval")
    ticks = [f"{st}\n{par}" if par else str(st) for st, par in zip(table["state"], table["parents"], strict=True)]
    ax.set_xticks(x, ticks, fontsize=7, rotation=0 if len(table) <= 8 else 90)
    ax.set_ylim(-0.02, 1.02)
    ax.set_ylabel(f"P({node} = state | parents)")
    ax.set_title(f"CPT of {node}: prior vs posterior")
    ax.legend(fontsize=7, loc="best")
    return ax



def plot_interval_by_rows(frame: pd.DataFrame, ax=None, title: str | None = None, color: str = "C0"):
    """A continuous what-if answer against the number of rows fitted (the frame of
    :func:`bnrl.experiments.whatif.interval_width_by_rows`): the credible band, the point answer, and the
    true answer as a dashed line when the frame has a ``truth`` column. Log-scaled rows."""
    ax = _axes(ax)
    n = frame["n"].to_numpy(dtype=float)
    ax.fill_between(n, frame["lower"].to_numpy(dtype=float), frame["upper"].to_numpy(dtype=float), color=color,
                    alpha=0.3, label="credible interval")
    ax.plot(n, frame["point"].to_numpy(dtype=float), "o-", color=color, label="posterior-mean network")
    if "truth" in frame:
        ax.axhline(float(frame["truth"].iloc[0]), color="k", ls="--", lw=1, label="true network")
    ax.set_xscale("log")
    ax.set_xlabel("rows fitted")
    ax.set_ylabel("answer")
    ax.legend(fontsize=7)
    if title:
        ax.set_title(title)
    return ax


def plot_answer_draws(draws, answer: Mapping[str, float], ax=None, truth: float | None = None,
                      title: str | None = None, color: str = "C0"):
    """Histogram of one query's answers over posterior draws (e.g. ``LinearGaussianPosterior.answer_draws``)
    with the ``answer`` dict's interval (``lower``/``upper``) and ``point`` marked, and ``truth`` if known."""
    ax = _axes(ax)
    ax.hist(np.asarray(draws, dtype=float).ravel(), bins=40, color=color, alpha=0.6, label="posterior draws")
    for key, style in (("lower", ":"), ("upper", ":")):
        ax.axvline(float(answer[key]), color=color, ls=style, lw=1.5)
    ax.axvline(float(answer["point"]), color=color, lw=2, label="posterior-mean network")
    if truth is not None:
        ax.axvline(float(truth), color="k", ls="--", lw=1, label="true network")
    ax.set_xlabel("answer")
    ax.set_ylabel("draws")
    ax.legend(fontsize=7)
    if title:
        ax.set_title(title)
    return ax
