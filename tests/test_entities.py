"""Entity tokens (bnrl.marl.entities): the split holds mpe2's flat observation exactly, on every task and size,
for mpe2's own environments and the batched worlds, with beliefs appended too; bad shapes are clear errors."""

import numpy as np
import pytest
import torch

from bnrl.envs.batched import BatchedMPE, n_landmarks
from bnrl.envs.mpe import make_env, stack_obs
from bnrl.errors import ConfigError
from bnrl.marl.entities import (
    TOKEN_TYPES,
    describe_layout,
    entity_tokens,
    flat_observation,
    n_tokens,
    token_dim,
)

F0 = len(TOKEN_TYPES)  # first feature column: x, y, vx, vy, cx, cy follow


def _mpe2_obs(task: str, n: int, steps: int = 3, seed: int = 0) -> torch.Tensor:
    env = make_env(task, n)
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        obs, *_ = env.step({a: int(rng.integers(5)) for a in env.possible_agents})
    out = torch.from_numpy(stack_obs(obs, env.possible_agents))
    env.close()
    return out


@pytest.mark.parametrize("task", ["spread", "line", "formation"])
@pytest.mark.parametrize("n", [3, 6])
def test_tokens_hold_the_flat_observation_exactly(task, n):
    obs = _mpe2_obs(task, n)  # mpe2's own float32 observations (n, obs_dim)
    tok = entity_tokens(obs, task)
    L = n_landmarks(task, n)
    assert tok.shape == (n, n_tokens(task, n), token_dim()) == (n, 1 + L + n - 1, 9)
    assert torch.equal(flat_observation(tok, task), obs)  # nothing lost, nothing rounded
    for i in range(n):
        types = tok[i, :, :F0].argmax(-1).tolist()
        assert types == [0] + [1] * L + [2] * (n - 1)
        assert torch.equal(tok[i, 0, F0:F0 + 4], torch.cat([obs[i, 2:4], obs[i, 0:2]]))  # self: pos, vel
        for k in range(L):  # landmark k relative to agent i, straight from o_i
            assert torch.equal(tok[i, 1 + k, F0:F0 + 2], obs[i, 4 + 2 * k:6 + 2 * k])
            assert not tok[i, 1 + k, F0 + 2:].any()
        others = [j for j in range(n) if j != i]
        for m, j in enumerate(others):
            row = tok[i, 1 + L + m, F0:]
            assert torch.equal(row[2:4], obs[j, 0:2])  # v_j, from o_j (the global observation)
            if task == "spread":  # relative position and comm: o_i's own numbers
                assert torch.equal(row[0:2], obs[i, 4 + 2 * L + 2 * m:6 + 2 * L + 2 * m])
            else:
                assert torch.equal(row[0:2], obs[j, 2:4] - obs[i, 2:4])
                assert not row[4:].any()


def test_spread_relative_positions_agree_with_the_team_positions():
    obs = _mpe2_obs("spread", 4, steps=5)
    tok = entity_tokens(obs, "spread")
    pos = obs[:, 2:4]
    for i in range(4):
        others = [j for j in range(4) if j != i]
        torch.testing.assert_close(tok[i, 5:, F0:F0 + 2], pos[others] - pos[i], atol=1e-6, rtol=0)


def test_batched_worlds_and_beliefs_and_leading_axes():
    env = BatchedMPE("spread", 5, 3, seed=1)
    env.reset()
    obs, _, _ = env.step(torch.randint(5, (3, 5)))
    belief = torch.rand(3, 5, 2, dtype=obs.dtype)
    full = torch.cat([obs, belief], dim=-1)
    tok = entity_tokens(full.unsqueeze(0), "spread", belief_size=2)  # an extra leading axis
    assert tok.shape == (1, 3, 5, 10, token_dim(2))
    assert torch.equal(flat_observation(tok, "spread", belief_size=2), full.unsqueeze(0))
    assert torch.equal(tok[0, :, :, 0, -2:], belief)  # b_i on the self token
    assert torch.equal(tok[0, :, 1, 6:, -2:], belief[:, [0, 2, 3, 4]])  # b_j on agent 1's other-agent tokens
    assert not tok[0, :, :, 1:6, -2:].any()  # landmarks carry no belief


def test_bad_shapes_are_clear_errors():
    obs = _mpe2_obs("spread", 3)
    with pytest.raises(ConfigError, match=r"spread observations of 3 agents have 18 numbers.*got 20"):
        entity_tokens(torch.cat([obs, obs[:, :2]], dim=-1), "spread")
    with pytest.raises(ConfigError, match=r"18 observation \+ 2 belief"):
        entity_tokens(obs, "spread", belief_size=2)
    with pytest.raises(ConfigError, match="n_agents >= 2"):
        entity_tokens(obs[:1], "spread")
    with pytest.raises(ConfigError, match="tensor"):
        entity_tokens(obs.numpy(), "spread")
    with pytest.raises(ConfigError, match="'spread', 'line', 'formation'"):
        entity_tokens(obs, "tag")
    with pytest.raises(ConfigError, match="shape"):
        flat_observation(torch.zeros(3, 5, 9), "spread")
    with pytest.raises(ConfigError, match="attention"):
        describe_layout("spread", "token")


def test_layout_names():
    assert describe_layout("spread", "agent", 3) == "spread agent-level observations (18 numbers per agent at N=3)"
    assert "2 belief" in describe_layout("spread", "agent", 3, belief_size=2)
    assert describe_layout("line", "entity").startswith("line entity tokens (self, 2 landmarks, N-1 other agents")
    assert "any N" in describe_layout("formation", "entity")


# --- the entity run's critic (ATMAConfig.entity_critic) ----------------------------------------------------
def _tiny(out, **kw):
    from bnrl.marl.atma import ATMAConfig

    base = dict(env="spread", n_agents=3, episodes=2, max_cycles=5, batch_size=8, hidden=8, embed=8,
                buffer_size=200, update_every=2, learning_starts=8, checkpoint_every=0, out=str(out),
                progress=False, num_envs=2, attention="entity")
    return ATMAConfig(**(base | kw))


def test_entity_run_trains_the_agent_level_critic_by_default_and_its_actor_still_moves(tmp_path):
    from bnrl.marl import atma
    from bnrl.marl.checkpoints import load_checkpoint

    actor, critic = atma._build(_tiny(tmp_path), 18, 5)
    assert isinstance(actor, atma.EntityActor) and type(critic) is atma.ATMACritic
    actor, critic = atma._build(_tiny(tmp_path, entity_critic="entity"), 18, 5)
    assert isinstance(critic, atma.EntityCritic)
    atma.train(_tiny(tmp_path / "run"))
    state = load_checkpoint(tmp_path / "run")
    assert state["config"]["entity_critic"] == "agent"
    assert any(k.startswith("encode.") for k in state["critic"])  # ATMACritic's (o_j, a_j) embedding
    for n in (3, 5):  # the actor is the entity one: it runs at another team size
        assert np.isfinite(atma.evaluate(tmp_path / "run", n_agents=n, episodes=1)["return"]).all()
    with pytest.raises(ConfigError, match=r"entity_critic='agent'.*'entity'.*new out folder"):
        atma.train(_tiny(tmp_path / "run", episodes=3, entity_critic="entity"))
    with pytest.raises(ConfigError, match="entity_critic=.* is not supported; use one of 'agent', 'entity'"):
        atma.train(_tiny(tmp_path / "bad", entity_critic="token"))


def test_an_entity_checkpoint_from_before_the_option_keeps_its_entity_critic(tmp_path):
    from bnrl.io import atomic_torch_save
    from bnrl.marl import atma
    from bnrl.marl.checkpoints import load_checkpoint

    out = tmp_path / "old"
    atma.train(_tiny(out, entity_critic="entity"))
    state = load_checkpoint(out)
    del state["config"]["entity_critic"]  # as written before entity_critic existed
    atomic_torch_save(state, out / "checkpoint.pt")
    assert atma._saved_config(load_checkpoint(out)).entity_critic == "entity"
    log = atma.train(_tiny(out, episodes=4, entity_critic="entity"))  # resumes with the same networks
    assert len(log) == 4
    with pytest.raises(ConfigError, match=r"entity_critic='entity'.*'agent'"):
        atma.train(_tiny(out, episodes=6))  # today's default would be another critic: refused, not mixed
    agent_state = dict(state, config={k: v for k, v in state["config"].items() if k != "attention"})
    assert atma._saved_config(agent_state).entity_critic == "agent"  # agent-level runs: the default, unused


# --- the transfer study over seeds (bnrl.experiments.marl_transfer) ----------------------------------------
def _fake_study(root, seeds=(0, 1)):
    import pandas as pd

    from bnrl.experiments.marl_transfer import seed_dir

    for s in seeds:
        rows = [{"env": "spread", "n_agents": n, "atma_entity_transferred": -10.0 * n - s,
                 "atma_entity_trained_at_n": -9.0 * n - s, "atma_agent_transferred": float("nan"),
                 "atma_agent_trained_at_n": -8.0 * n, "random": -12.0 * n} for n in (3, 4)]
        seed_dir(root, s).mkdir(parents=True)
        pd.DataFrame(rows).to_csv(seed_dir(root, s) / "transfer.csv", index=False)


def test_transfer_frames_over_seeds(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    from bnrl.errors import FileFormatError
    from bnrl.experiments.marl_transfer import (
        COLUMNS,
        collect_transfer,
        describe_transfer,
        plot_transfer,
        ship_transfer,
        summarize_transfer,
        wide_transfer,
    )
    from bnrl.experiments.shipped import load_shipped

    _fake_study(tmp_path)
    long = collect_transfer(tmp_path, [0, 1])
    assert list(long.columns) == ["env", "n_agents", "column", "seed", "return"]
    assert len(long) == 2 * 2 * len(COLUMNS)  # the agent-level transferred NaNs are dropped
    summary = summarize_transfer(long).set_index(["n_agents", "column"])
    row = summary.loc[(4, "atma_entity_transferred")]
    assert row["mean"] == -40.5 and row["min"] == -41 and row["max"] == -40 and row["seeds"] == 2
    assert abs(row["sd"] - 0.5**0.5) < 1e-12
    assert row["closed"] == (-40.5 + 48) / (-36.5 + 48)  # share of the random-to-trained-at-N gap
    wide = wide_transfer(long)
    assert list(wide.columns) == ["env", "n_agents", *COLUMNS] and wide.loc[1, "random"] == -48
    text = describe_transfer(long)
    assert text.startswith("N=4: trained at N=3 -40.50 (2 seeds), entity trained at N -36.50 (2 seeds)")
    assert "agent-level trained at N -32.00 (2 seeds), random -48.00 (2 seeds)" in text
    cut = long[~((long.column == "atma_entity_trained_at_n") & (long.n_agents == 4))]
    assert "entity trained at N not trained" in describe_transfer(cut)  # a study cut short says so
    ax = plot_transfer(long)
    assert len(ax.get_lines()) >= len(COLUMNS) and "N=3" in ax.get_title()
    path = ship_transfer(tmp_path, [0, 1], "bnrl bench marl_transfer", root=tmp_path / "data")
    shipped, meta = load_shipped("marl_transfer_spread", root=tmp_path / "data")
    assert meta["command"] == "bnrl bench marl_transfer" and path.exists()
    assert len(shipped) == len(long) and set(shipped.column) == set(COLUMNS)
    with pytest.raises(FileFormatError, match="seed 2"):
        collect_transfer(tmp_path, [0, 2])
    with pytest.raises(ConfigError, match="no rows for env='line'"):
        plot_transfer(long, env="line")
    with pytest.raises(ConfigError, match="long frame"):
        summarize_transfer(wide)


def test_transfer_cells_and_a_study_cut_short(tmp_path):
    import json

    from bnrl.experiments.marl_transfer import finished, seed_dir, seed_table, transfer_cells

    cells = transfer_cells(tmp_path, seeds=(0, 1), episodes=10, sizes=(4, 6))
    order = [(c["n_agents"], c["algo"], c["seed"]) for c in cells]
    assert order[:6] == [(3, "atma_entity", 0), (3, "atma_entity", 1), (3, "atma_agent", 0), (3, "atma_agent", 1),
                         (3, "random", 0), (3, "random", 1)]  # smallest N first, the seeds side by side
    assert [n for n, *_ in order[6:]] == [4] * 4 + [6] * 4 and all(a != "random" for _, a, _ in order[6:])
    assert all(c["root"] == str(seed_dir(tmp_path, c["seed"]) / "runs") for c in cells)
    run = seed_dir(tmp_path, 0) / "runs" / "atma_entity_spread_s0"
    run.mkdir(parents=True)
    assert not finished(run, 10)
    (run / "result.json").write_text(json.dumps({"episodes": 5}))
    assert not finished(run, 10)  # a shorter run is not this study's
    table = seed_table(tmp_path, 0, episodes=10, sizes=(4,), eval_episodes=2)
    assert list(table.n_agents) == [3, 4] and table.random.notna().all()
    assert table.drop(columns=["env", "n_agents", "random"]).isna().all().all()  # nothing trained: all missing


def test_batched_returns_run_a_trained_actor_at_another_size(tmp_path):
    from bnrl.experiments.marl_transfer import batched_returns
    from bnrl.marl import atma

    atma.train(_tiny(tmp_path / "run"))
    r4 = batched_returns(tmp_path / "run", 4, episodes=6, seed=3)
    assert r4.shape == (6,) and np.isfinite(r4).all()
    np.testing.assert_array_equal(r4, batched_returns(tmp_path / "run", 4, episodes=6, seed=3))  # same seed
    atma.train(_tiny(tmp_path / "agent", attention="agent"))
    with pytest.raises(ConfigError, match="cannot run at that team size"):
        batched_returns(tmp_path / "agent", 4)
