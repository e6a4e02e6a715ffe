"""Matplotlib figures used by the notebooks and the report. Each function returns the ``Axes`` it drew on."""

from __future__ import annotations

from collections.abc import Mapping

import matplotlib.pyplot as plt
import networkx as nx
import numpy as np
import pandas as pd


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
    from bnrl.graphs import to_digraph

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
    from bnrl.graphs import to_digraph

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

    from bnrl.errors import ConfigError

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
