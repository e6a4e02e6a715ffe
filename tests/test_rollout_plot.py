"""The rendered rollout: positions recorded from mpe2's world, drawn large with a legend."""

import numpy as np
import pytest

from bnrl.envs.mpe import record_rollout
from bnrl.errors import ConfigError
from bnrl.plots import plot_rollout


def _still(obs):
    return np.zeros(obs.shape[0], dtype=int)  # action 0: no move


def test_record_rollout_rows_and_reproducibility():
    pos = record_rollout("spread", _still, n_agents=3, seed=4, max_cycles=6)
    assert set(pos.columns) == {"step", "kind", "index", "x", "y", "size", "reward"}
    assert pos.step.max() == 6 and len(pos) == 7 * (3 + 3)  # spread: as many landmarks as agents
    assert np.isnan(pos[pos.step == 0].reward).all() and pos[pos.step > 0].reward.notna().all()
    # agents that never move stay where reset put them; landmarks never move
    first = pos[pos.step == 0].set_index(["kind", "index"])[["x", "y"]]
    last = pos[pos.step == 6].set_index(["kind", "index"])[["x", "y"]]
    np.testing.assert_allclose(first.to_numpy(), last.to_numpy())
    again = record_rollout("spread", _still, n_agents=3, seed=4, max_cycles=6)
    assert pos.equals(again)
    moved = record_rollout("spread", lambda o: np.full(o.shape[0], 1), n_agents=3, seed=4, max_cycles=6)
    assert not np.allclose(moved[moved.kind == "agent"].x.to_numpy(), pos[pos.kind == "agent"].x.to_numpy())


def test_plot_rollout_draws_every_entity_with_a_legend():
    import matplotlib

    matplotlib.use("Agg")
    pos = record_rollout("line", _still, n_agents=4, seed=1, max_cycles=9)
    axes = plot_rollout(pos, title="line")
    assert len(axes) == 4 and [ax.get_title() for ax in axes][0] == "step 0"
    labels = [t.get_text() for t in axes[-1].get_legend().get_texts()]
    assert labels == ["agent 0", "agent 1", "agent 2", "agent 3", "landmark", "trail so far"]
    assert "true radii" in axes[-1].get_legend().get_title().get_text()


def test_bad_task_is_a_clear_error():
    with pytest.raises(ConfigError):
        record_rollout("tag", _still)
