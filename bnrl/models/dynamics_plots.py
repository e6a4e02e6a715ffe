"""Plots of the Bayesian RL posteriors: prior to posterior per state-action, rollouts, regret, hyperparameters.

Each function draws on matplotlib axes and returns the figure, so notebooks stay free of logic.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import pandas as pd

__all__ = ["plot_hyperparameters", "plot_regret_curves", "plot_rollout_returns", "plot_transition_posteriors"]


def plot_transition_posteriors(snapshots: Mapping[int, object], level: float = 0.9, action_names=("left", "right")):
    """Small multiples, one panel per (s, a): P(s' | s, a)'s mean and interval at each snapshot.

    ``snapshots`` maps a label (e.g. episodes seen) to a :class:`bnrl.models.dynamics.TabularPosterior`;
    the first is drawn lightest. Returns the figure.
    """
    import matplotlib.pyplot as plt

    posts = list(snapshots.items())
    S, A = posts[0][1].n_states, posts[0][1].n_actions
    fig, axes = plt.subplots(A, S, figsize=(1.9 * S, 1.9 * A + 0.6), sharex=True, sharey=True, squeeze=False)
    width = 0.8 / len(posts)
    colors = plt.cm.viridis(np.linspace(0.15, 0.85, len(posts)))
    for k, (label, post) in enumerate(posts):
        table = post.transition_intervals(level)
        for (s, a), part in table.groupby(["s", "a"]):
            ax = axes[a, s]
            x = part["s_next"].to_numpy() + (k - (len(posts) - 1) / 2) * width
            mean = part["mean"].to_numpy()
            err = np.vstack([mean - part["lower"].to_numpy(), part["upper"].to_numpy() - mean])
            ax.bar(x, mean, width=width, color=colors[k], yerr=np.clip(err, 0, None), capsize=1,
                   error_kw={"lw": 0.6}, label=str(label) if (s, a) == (0, 0) else None)
            if k == len(posts) - 1:
                ax.set_title(f"s={s}, {action_names[a] if a < len(action_names) else a}\nn={int(part['count'].sum())}",
                             fontsize=7)
    for ax in axes.ravel():
        ax.set_xticks(range(S))
        ax.tick_params(labelsize=6)
        ax.set_ylim(0, 1.05)
    axes[0, 0].legend(title="episodes", fontsize=6, title_fontsize=6)
    fig.supxlabel("next state s'", fontsize=8)
    fig.supylabel("P(s' | s, a)", fontsize=8)
    fig.tight_layout()
    return fig


def plot_regret_curves(curves: pd.DataFrame, column: str = "regret", ax=None, log_y: bool = False):
    """Mean cumulative regret per agent over episodes with a +-1 standard-error band across seeds."""
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(figsize=(6, 3.5))
    for agent, part in curves.groupby("agent", sort=False):
        wide = part.pivot(index="episode", columns="seed", values=column)
        mean = wide.mean(axis=1)
        se = wide.std(axis=1, ddof=1) / np.sqrt(wide.shape[1]) if wide.shape[1] > 1 else 0 * mean
        ax.plot(mean.index, mean, label=agent)
        ax.fill_between(mean.index, mean - se, mean + se, alpha=0.25)
    ax.set_xlabel("episode")
    ax.set_ylabel(f"cumulative {column.replace('_', ' ')}")
    if log_y:
        ax.set_yscale("symlog")
    ax.legend(fontsize=7)
    return ax.figure


def plot_rollout_returns(rollouts: pd.DataFrame, true_returns=None, ax=None):
    """Histogram of posterior-predictive episode returns, beside the true env's returns if given."""
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(figsize=(5, 3))
    returns = rollouts.groupby("rollout")["reward"].sum()
    bins = np.histogram_bin_edges(np.concatenate([returns, [] if true_returns is None else true_returns]), 30)
    ax.hist(returns, bins=bins, alpha=0.6, density=True, label="posterior predictive")
    if true_returns is not None:
        ax.hist(true_returns, bins=bins, alpha=0.6, density=True, label="true env")
    ax.set_xlabel("episode return")
    ax.set_ylabel("density")
    ax.legend(fontsize=7)
    return ax.figure


def plot_hyperparameters(prior: Mapping[str, np.ndarray], posterior: Mapping[str, np.ndarray],
                         action_names=("left", "right")):
    """Prior vs posterior of the river prior's ``kappa`` (log scale) and ``phi`` per action."""
    import matplotlib.pyplot as plt

    A = posterior["kappa"].shape[-1]
    fig, axes = plt.subplots(A, 4, figsize=(10, 2.2 * A), squeeze=False)
    for a in range(A):
        panels = [("log kappa", np.log(prior["kappa"][:, a]), np.log(posterior["kappa"][:, a]))]
        panels += [(f"phi[{m}]", prior["phi"][:, a, k], posterior["phi"][:, a, k])
                   for k, m in enumerate(("left", "stay", "right"))]
        for ax, (name, pr, po) in zip(axes[a], panels, strict=True):
            bins = np.histogram_bin_edges(np.concatenate([pr, po]), 25)
            ax.hist(pr, bins=bins, density=True, alpha=0.5, color="0.6", label="prior")
            ax.hist(po, bins=bins, density=True, alpha=0.7, color="C0", label="posterior")
            ax.set_title(f"{action_names[a] if a < len(action_names) else a}: {name}", fontsize=8)
            ax.tick_params(labelsize=6)
    axes[0, 0].legend(fontsize=6)
    fig.tight_layout()
    return fig
