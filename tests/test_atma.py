"""ATMA (eqs 15-18): eq 15 vs torch's SDPA, permutation invariance, any team size (agent-level and entity
attention), smoke run, determinism, resume, transfer at evaluation (spread too, and through the CLI),
observation-layout mismatches, checkpoint and config errors."""

import json
import math

import numpy as np
import pandas as pd
import pytest
import torch
import torch.nn.functional as F

import bnrl.marl.atma as atma
from bnrl.errors import CheckpointError, ConfigError, LayoutMismatchError
from bnrl.marl.atma import (
    ATMAActor,
    ATMAConfig,
    ATMACritic,
    EntityActor,
    EntityCritic,
    aggregate,
    attention_weights,
    critic_target,
    evaluate,
    train,
)
from bnrl.marl.checkpoints import load_checkpoint
from bnrl.marl.log import LOG_COLUMNS
from bnrl.marl.replay import ReplayBuffer


def tiny(out, **kw) -> ATMAConfig:
    base = dict(env="spread", n_agents=3, episodes=3, max_cycles=5, batch_size=8, hidden=8, embed=8,
                buffer_size=200, update_every=2, learning_starts=8, checkpoint_every=0, out=str(out),
                progress=False, num_envs=2)
    return ATMAConfig(**(base | kw))


def test_eq15_16_is_scaled_dot_product_attention():
    torch.manual_seed(0)
    q, k, v = torch.randn(4, 3, 7, 16), torch.randn(4, 3, 5, 16), torch.randn(4, 3, 5, 11)
    w = attention_weights(q, k, math.sqrt(16))
    torch.testing.assert_close(w.sum(-1), torch.ones(4, 3, 7))
    torch.testing.assert_close(aggregate(w, v), F.scaled_dot_product_attention(q, k, v), atol=1e-6, rtol=0)
    # one query by hand: w_j = exp(q.k_j / kappa) / sum_l exp(q.k_l / kappa), h = sum_j w_j v_j
    s = (k[0, 0] @ q[0, 0, 0]) / 2.5
    wj = torch.exp(s) / torch.exp(s).sum()
    torch.testing.assert_close(attention_weights(q, k, 2.5)[0, 0, 0], wj)
    torch.testing.assert_close(aggregate(attention_weights(q, k, 2.5), v)[0, 0, 0], wj @ v[0, 0])


def test_attend_is_eqs15_17_and_skipping_the_weights_keeps_h():
    torch.manual_seed(0)
    q, k, v = torch.randn(2, 6, 3, 8), torch.randn(2, 6, 4, 8), torch.randn(2, 6, 4, 5)
    torch.testing.assert_close(atma.attend(q, k, v, 1.7), aggregate(attention_weights(q, k, 1.7), v))
    for heads in (1, 2):
        att = atma.SetAttention(1, 8, 8, 8, heads=heads)
        x = torch.randn(1, 5, 3, 8)
        h, w = att(x, x)
        h_fast, none = att(x, x, need_weights=False)
        assert none is None and w.shape == (1, 5, 3, 3)
        torch.testing.assert_close(h_fast, h)


@pytest.mark.parametrize("n", [2, 3, 5])
def test_own_action_q_is_the_n_critic_passes_of_eq7(n):
    """Q_i with agent i's action replaced (eq 7's pass i) for every i in one call equals n critic passes."""
    torch.manual_seed(n)
    S, d, A = 7, 6, 5
    critic = ATMACritic(1, d, A, 8, 8)
    obs, act = torch.randn(S, n, d), F.one_hot(torch.randint(A, (S, n)), A).float()
    own = F.one_hot(torch.randint(A, (S, n)), A).float().requires_grad_()
    fast = critic.own_action_q(obs, act, own)
    agent = torch.arange(n).reshape(1, n, 1)
    passes = torch.stack([critic(obs, torch.where(agent == i, own, act))[:, i] for i in range(n)], dim=-1)
    torch.testing.assert_close(fast, passes, atol=1e-6, rtol=1e-5)
    g_fast = torch.autograd.grad(fast.sum(), own)[0]
    g_ref = torch.autograd.grad(passes.sum(), own)[0]
    torch.testing.assert_close(g_fast, g_ref, atol=1e-6, rtol=1e-5)
    with pytest.raises(ConfigError, match="shared critic"):
        ATMACritic(n, d, A, 8, 8).own_action_q(obs, act, own)


def test_shared_update_takes_the_one_pass_eq7(monkeypatch):
    """With shared weights and one minibatch, eq 7's actor loss goes through own_action_q, and it gives the
    same update as the n expanded critic passes it replaces."""
    import copy

    from bnrl.marl.atma import update

    rng = np.random.default_rng(2)
    batch = _random_buffer(rng, 3, 4, 5).sample(rng, 6, 1)
    cfg = ATMAConfig(env="spread")
    results = {}
    for fast in (True, False):
        torch.manual_seed(0)
        actor, critic = ATMAActor(1, 4, 5, 8, 8), ATMACritic(1, 4, 5, 8, 8)
        calls = []
        real = ATMACritic.own_action_q
        if fast:
            def counted(self, *a, calls=calls, real=real):
                calls.append(1)
                return real(self, *a)
            monkeypatch.setattr(ATMACritic, "own_action_q", counted)
        else:  # the reference: learner i's critic pass on the joint actions, for every i
            def slow(self, obs, act, own):
                mine = torch.arange(obs.shape[1]).reshape(1, -1, 1)
                return torch.stack([self(obs, torch.where(mine == i, own, act))[:, i] for i in range(obs.shape[1])], -1)
            monkeypatch.setattr(ATMACritic, "own_action_q", slow)
        opts = torch.optim.Adam(actor.parameters()), torch.optim.Adam(critic.parameters())
        torch.manual_seed(1)
        update(batch, actor, critic, copy.deepcopy(actor), copy.deepcopy(critic), *opts, cfg)
        results[fast] = [p.detach().clone() for p in actor.parameters()]
        assert calls == ([1] if fast else [])
        monkeypatch.setattr(ATMACritic, "own_action_q", real)
    for a, b in zip(results[True], results[False], strict=True):
        torch.testing.assert_close(a, b, atol=1e-6, rtol=1e-5)


# --- the fast paths against the plain formulas (same function to float rounding, values and gradients) ---
def _plain_attention(xq, xs, att):
    """Eqs 15-17 spelled out on one model's matrices: softmax over the last axis, then the weighted sum."""
    q, k, v = xq @ att.Wq[0], xs @ att.Wk[0], xs @ att.Wv[0]
    return torch.softmax(q @ k.transpose(-1, -2) / att.kappa, dim=-1) @ v


def _plain_mlp(net, x):
    last = len(net.weights) - 1
    for k, (w, b) in enumerate(zip(net.weights, net.biases, strict=True)):
        x = x @ w[0] + b[0]
        x = torch.relu(x) if k < last else x
    return x


def _plain_actor(actor, obs):
    return _plain_mlp(actor.fuse, torch.cat([obs, _plain_attention(obs, obs, actor.attention)], dim=-1))


def _plain_critic(critic, obs, act):
    e = torch.relu(_plain_mlp(critic.encode, torch.cat([obs, act], dim=-1)))
    return _plain_mlp(critic.head, torch.cat([e, _plain_attention(e, e, critic.attention)], dim=-1)).squeeze(-1)


def _plain_own_action_q(critic, obs, act, own):
    mine = torch.arange(obs.shape[-2]).reshape(-1, 1)
    return torch.stack([_plain_critic(critic, obs, torch.where(mine == i, own, act))[..., i]
                        for i in range(obs.shape[-2])], dim=-1)


def _grads(out, tensors):
    return torch.autograd.grad(out.square().sum(), tensors, allow_unused=True)


def _close(fast, plain):
    """Equal to float32 rounding: 1e-5 relative to the tensor's own scale (sums reordered may differ so much)."""
    torch.testing.assert_close(fast, plain, rtol=1e-5, atol=1e-5 * float(plain.detach().abs().max()))


@pytest.mark.parametrize(("lead", "nq", "n"), [((2, 6), 3, 3), ((2, 6), 1, 4), ((2, 3), 12, 12), ((2, 2, 4), 5, 5),
                                              ((7,), 3, 2)])
def test_attend_is_the_plain_softmax_sum(lead, nq, n):
    """attend (explicit products for small sets, the fused kernel otherwise) = softmax_j(q.k_j/kappa) v_j."""
    torch.manual_seed(0)
    q = torch.randn(*lead, nq, 16, requires_grad=True)
    k, v = torch.randn(*lead, n, 16, requires_grad=True), torch.randn(*lead, n, 8, requires_grad=True)
    plain = torch.softmax(q @ k.transpose(-1, -2) / 1.3, dim=-1) @ v
    fast = atma.attend(q, k, v, 1.3)
    _close(fast, plain)
    _close(attention_weights(q, k, 1.3), torch.softmax(q @ k.transpose(-1, -2) / 1.3, dim=-1))
    for g_fast, g_plain in zip(_grads(fast, (q, k, v)), _grads(plain, (q, k, v)), strict=True):
        _close(g_fast, g_plain)


@pytest.mark.parametrize("n", [2, 3, 5])
def test_shared_networks_are_the_plain_formulas(n):
    """With shared weights the actor, the critic and own_action_q take their fast paths; each equals the plain
    formulas (cat, softmax over the last axis, one matmul per step) in value and in every gradient."""
    torch.manual_seed(n)
    S, d, A = 9, 6, 5
    actor, critic = ATMAActor(1, d, A, 16, 8), ATMACritic(1, d, A, 16, 8)
    obs = torch.randn(2, S, n, d)
    act = F.one_hot(torch.randint(A, (2, S, n)), A).float()
    own = torch.softmax(torch.randn(S, n, A), -1).requires_grad_()
    pa, pc = list(actor.parameters()), list(critic.parameters())
    cases = [(actor(obs), _plain_actor(actor, obs), pa), (critic(obs, act), _plain_critic(critic, obs, act), pc),
             (critic.own_action_q(obs[0], act[0], own), _plain_own_action_q(critic, obs[0], act[0], own), [own, *pc])]
    _close(actor(obs, return_weights=True)[0], cases[0][1])
    for fast, plain, params in cases:
        _close(fast, plain)
        for g_fast, g_plain in zip(_grads(fast, params), _grads(plain, params), strict=True):
            _close(g_fast, g_plain)


def test_update_is_the_update_of_the_plain_networks(monkeypatch):
    """Three default updates (shared weights, one minibatch) with the fast networks end at the same weights as
    with the plain formulas in their place (the same noise draws: the same seed), to float rounding."""
    import copy

    from bnrl.marl.atma import update

    rng = np.random.default_rng(3)
    batch = _random_buffer(rng, 3, 6, 5, steps=40).sample(rng, 16, 1)
    cfg = ATMAConfig(env="spread")
    ends = {}
    for plain in (False, True):
        if plain:
            monkeypatch.setattr(ATMAActor, "forward", lambda self, obs, return_weights=False: _plain_actor(self, obs))
            monkeypatch.setattr(ATMACritic, "forward", _plain_critic)
            monkeypatch.setattr(ATMACritic, "own_action_q", _plain_own_action_q)
        torch.manual_seed(0)
        actor, critic = ATMAActor(1, 6, 5, 16, 16), ATMACritic(1, 6, 5, 16, 16)
        nets = (actor, critic, copy.deepcopy(actor), copy.deepcopy(critic))
        opts = torch.optim.Adam(actor.parameters(), lr=cfg.lr), torch.optim.Adam(critic.parameters(), lr=cfg.lr)
        torch.manual_seed(1)
        losses = [update(batch, *nets, *opts, cfg) for _ in range(3)]
        ends[plain] = losses, [p.detach().clone() for net in nets for p in net.parameters()]
    np.testing.assert_allclose(ends[False][0], ends[True][0], rtol=1e-5)
    for fast, plain in zip(ends[False][1], ends[True][1], strict=True):
        _close(fast, plain)


def test_state_dict_layout_is_unchanged():
    """The fast paths read the stored parameters as they are: the keys and shapes checkpoints hold stay."""
    want_actor = {"attention.Wq": (1, 18, 64), "attention.Wk": (1, 18, 64), "attention.Wv": (1, 18, 64),
                  "fuse.weights.0": (1, 82, 64), "fuse.weights.1": (1, 64, 64), "fuse.weights.2": (1, 64, 5),
                  "fuse.biases.0": (1, 1, 64), "fuse.biases.1": (1, 1, 64), "fuse.biases.2": (1, 1, 5)}
    want_critic = {"encode.weights.0": (1, 23, 64), "encode.biases.0": (1, 1, 64), "attention.Wq": (1, 64, 64),
                   "attention.Wk": (1, 64, 64), "attention.Wv": (1, 64, 64), "head.weights.0": (1, 128, 64),
                   "head.weights.1": (1, 64, 64), "head.weights.2": (1, 64, 1), "head.biases.0": (1, 1, 64),
                   "head.biases.1": (1, 1, 64), "head.biases.2": (1, 1, 1)}
    for net, want in ((ATMAActor(1, 18, 5), want_actor), (ATMACritic(1, 18, 5), want_critic)):
        assert {k: tuple(v.shape) for k, v in net.state_dict().items()} == want


def test_heads_are_eq15_per_part():
    """heads=2: each half of Q o, K o, V o has its own eq 15 weights; h concatenates the halves."""
    torch.manual_seed(0)
    att = atma.SetAttention(1, 8, 8, 8, heads=2)
    x = torch.randn(1, 5, 4, 8)
    h, w = att(x[:, :, :1], x)
    q, k, v = x[:, :, :1] @ att.Wq[0], x @ att.Wk[0], x @ att.Wv[0]
    parts = [F.scaled_dot_product_attention(q[..., i:i + 4], k[..., i:i + 4], v[..., i:i + 4]) for i in (0, 4)]
    torch.testing.assert_close(h, torch.cat(parts, dim=-1), atol=1e-6, rtol=0)
    assert w.shape == (1, 5, 1, 4)
    torch.testing.assert_close(w.sum(-1), torch.ones(1, 5, 1))
    with pytest.raises(ConfigError, match="multiple of heads=3"):
        atma.SetAttention(1, 8, 8, 8, heads=3)


@pytest.mark.parametrize("share", [True, False])
def test_permutation_invariant_in_the_other_agents(share):
    torch.manual_seed(0)
    n, d, A = 4, 6, 5
    actor, critic = ATMAActor(1 if share else n, d, A, 8, 8), ATMACritic(1 if share else n, d, A, 8, 8)
    obs, act = torch.randn(7, n, d), F.one_hot(torch.randint(A, (7, n)), A).float()
    logits, q = actor(obs), critic(obs, act)
    assert logits.shape == (7, n, A) and q.shape == (7, n)
    perm = [0, 3, 1, 2]  # agent 0 keeps its place (and its own weights); the others are shuffled
    logits_p, q_p = actor(obs[:, perm]), critic(obs[:, perm], act[:, perm])
    torch.testing.assert_close(logits_p[:, 0], logits[:, 0])
    torch.testing.assert_close(q_p[:, 0], q[:, 0])
    if share:  # shared weights: the whole output is permutation-equivariant
        torch.testing.assert_close(logits_p, logits[:, perm])
        torch.testing.assert_close(q_p, q[:, perm])


def test_same_weights_run_any_team_size():
    torch.manual_seed(0)
    actor, critic = ATMAActor(1, 6, 5, 8, 8), ATMACritic(1, 6, 5, 8, 8)
    for n in (3, 5):
        obs = torch.randn(2, 4, n, 6)
        logits, w = actor(obs, return_weights=True)
        assert logits.shape == (2, 4, n, 5) and w.shape == (2, 4, n, n)
        torch.testing.assert_close(w.sum(-1), torch.ones(2, 4, n))
        assert critic(obs, F.one_hot(torch.randint(5, (2, 4, n)), 5).float()).shape == (2, 4, n)


def _random_buffer(rng, n: int, d: int, A: int, steps: int = 20) -> ReplayBuffer:
    buf = ReplayBuffer(50, n, d, A)
    for _ in range(steps):
        buf.add(rng.normal(size=(n, d)), rng.integers(A, size=n), rng.normal(size=n), rng.normal(size=(n, d)),
                rng.integers(2, size=n))
    return buf


def test_critic_target_is_eq8():
    torch.manual_seed(0)
    n, d, A, gamma = 3, 4, 5, 0.9
    rng = np.random.default_rng(0)
    buf = _random_buffer(rng, n, d, A)
    batch = buf.sample(rng, 6, n)
    actor, critic = ATMAActor(1, d, A, 8, 8), ATMACritic(1, d, A, 8, 8)
    y = critic_target(batch, actor, critic, gamma, "greedy")
    for i in range(n):
        o = batch["next_obs"][i]  # learner i's minibatch (B, n, d)
        a = F.one_hot(actor(o).argmax(-1), A).float()
        expected = batch["rew"][i, :, i] + gamma * (1 - batch["done"][i, :, i]) * critic(o, a)[:, i]
        torch.testing.assert_close(y[i], expected)


def test_shared_minibatch_target_and_update():
    """One minibatch for every agent (ATMA's default with shared weights): eq 8 per agent on the same rows."""
    torch.manual_seed(0)
    n, d, A, gamma = 3, 4, 5, 0.9
    rng = np.random.default_rng(1)
    buf = _random_buffer(rng, n, d, A)
    batch = buf.sample(rng, 6, 1)
    actor, critic = ATMAActor(1, d, A, 8, 8), ATMACritic(1, d, A, 8, 8)
    y = critic_target(batch, actor, critic, gamma, "greedy")
    assert y.shape == (n, 6)
    o = batch["next_obs"][0]
    a = F.one_hot(actor(o).argmax(-1), A).float()
    q = critic(o, a)
    for i in range(n):
        expected = batch["rew"][0, :, i] + gamma * (1 - batch["done"][0, :, i]) * q[:, i]
        torch.testing.assert_close(y[i], expected)
    import copy

    from bnrl.marl.atma import update

    cfg = ATMAConfig(env="spread")
    opt_a, opt_c = torch.optim.Adam(actor.parameters()), torch.optim.Adam(critic.parameters())
    before = [p.detach().clone() for p in actor.parameters()]
    c_loss, a_loss = update(batch, actor, critic, copy.deepcopy(actor), copy.deepcopy(critic), opt_a, opt_c, cfg)
    assert np.isfinite(c_loss) and np.isfinite(a_loss)
    assert any(not torch.equal(b, p) for b, p in zip(before, actor.parameters(), strict=True))


def test_smoke_run_writes_log(tmp_path):
    log = train(tiny(tmp_path / "run"))
    on_disk = pd.read_csv(tmp_path / "run" / "log.csv")
    assert list(on_disk.columns[:4]) == list(LOG_COLUMNS)
    assert on_disk["episode"].tolist() == [0, 1, 2]
    assert np.isfinite(on_disk["return"]).all()
    assert np.isfinite(on_disk.loc[1:, ["critic_loss", "actor_loss"]].to_numpy()).all()
    pd.testing.assert_frame_equal(log, on_disk, check_dtype=False)


@pytest.mark.parametrize("num_envs", [1, 2])  # one mpe2 environment, or BatchedMPE
def test_same_seed_same_log(tmp_path, num_envs):
    a = train(tiny(tmp_path / "a", seed=3, num_envs=num_envs))
    b = train(tiny(tmp_path / "b", seed=3, num_envs=num_envs))
    c = train(tiny(tmp_path / "c", seed=4, num_envs=num_envs))
    pd.testing.assert_frame_equal(a, b)
    assert not a["return"].equals(c["return"])
    assert a["steps"].tolist() == [5, 10, 15]


@pytest.mark.parametrize("attention", ["agent", "entity"])
def test_evaluate_at_another_team_size(tmp_path, attention):
    out = tmp_path / "line"
    train(tiny(out, env="line", episodes=2, attention=attention))
    for n in (3, 5):
        ev = evaluate(out, n_agents=n, episodes=2, seed=0)
        assert list(ev.columns) == ["episode", "return"] and len(ev) == 2 and np.isfinite(ev["return"]).all()
    pd.testing.assert_frame_equal(evaluate(out, episodes=2, seed=1), evaluate(out, n_agents=3, episodes=2, seed=1))
    train(tiny(tmp_path / "spread", episodes=1, attention=attention))
    if attention == "agent":  # spread's observations grow with N, so its agent-level policy cannot move
        with pytest.raises(ConfigError, match=r"18 numbers.*n_agents=3.*24.*n_agents=4.*attention='entity'"):
            evaluate(tmp_path / "spread", n_agents=4)
        return
    for n in (2, 4, 6):  # entity tokens: the N=3 spread policy runs at any size
        policy, meta, _ = atma.load_policy(tmp_path / "spread", n_agents=n)
        assert meta["obs_dim"] == 4 + 2 * n + 4 * (n - 1) and meta["trained_n_agents"] == 3
        assert policy(np.zeros((n, meta["obs_dim"]), np.float32)).shape == (n, 5)
        with pytest.raises(ConfigError, match="numbers per agent"):
            policy(np.zeros((n, 18 if n != 3 else 24), np.float32))
        assert np.isfinite(evaluate(tmp_path / "spread", n_agents=n, episodes=1)["return"]).all()
    # one network per agent: tied to the team size
    train(tiny(tmp_path / "own", env="formation", episodes=1, share_policy=False, attention="agent"))
    assert np.isfinite(evaluate(tmp_path / "own", episodes=1)["return"]).all()
    with pytest.raises(ConfigError, match="share_policy=False"):
        evaluate(tmp_path / "own", n_agents=4)


def test_checkpoint_from_another_env(tmp_path):
    out = tmp_path / "run"
    train(tiny(out, episodes=1))
    with pytest.raises(ConfigError, match=r"'spread'.*'line'"):
        evaluate(out, env="line")
    with pytest.raises(ConfigError, match=r"'spread'.*'line'"):
        train(tiny(out, env="line"))
    with pytest.raises(ConfigError, match=r"n_agents=3.*n_agents=4"):
        train(tiny(out, n_agents=4))
    with pytest.raises(ConfigError, match=r"algo='maddpg'|'atma'.*'maddpg'"):
        from bnrl.marl.maddpg import evaluate as maddpg_evaluate

        maddpg_evaluate(out)


def test_bad_config(tmp_path):
    for kw, match in ((dict(env="nope"), "'spread', 'line', 'formation'"), (dict(n_agents=1), ">= 2"),
                      (dict(embed=0), "embed"), (dict(kappa=0.0), "kappa"),
                      (dict(target_action="x"), "target_action"), (dict(tau=0.0), "tau"),
                      (dict(attention="token"), "attention='token' is not supported; use one of 'agent', 'entity'"),
                      (dict(attention="entity", share_policy=False), "needs share_policy=True"),
                      (dict(entity_layers=0), "entity_layers"),
                      (dict(entity_heads=3), "multiple of entity_heads=3")):
        with pytest.raises(ConfigError, match=match):
            train(tiny(tmp_path / "bad", **kw))
    with pytest.raises(ConfigError, match="no checkpoint"):
        evaluate(tmp_path / "nothing")


# --- entity attention -------------------------------------------------------------------------------------
def _team_obs(task: str, n: int, count: int = 4) -> torch.Tensor:
    from bnrl.envs.batched import BatchedMPE

    env = BatchedMPE(task, n, count, seed=n)
    env.reset()
    return env.step(torch.randint(5, (count, n)))[0].float()


@pytest.mark.parametrize("task", ["spread", "line", "formation"])
def test_one_entity_network_runs_at_n3_and_n6(task):
    torch.manual_seed(0)
    actor, critic = EntityActor(task, 5, 8, 8, heads=2), EntityCritic(task, 5, 8, 8, heads=2)
    n_weights = sum(p.numel() for p in actor.parameters())
    for n in (3, 6):
        obs = _team_obs(task, n)
        act = F.one_hot(torch.randint(5, (4, n)), 5).float()
        logits, w = actor(obs, return_weights=True)
        n_tokens = 1 + {"spread": n, "line": 2, "formation": 1}[task] + n - 1
        assert logits.shape == (4, n, 5) and w.shape == (4, n, n_tokens)
        torch.testing.assert_close(w.sum(-1), torch.ones(4, n))
        assert critic(obs, act).shape == (4, n) and torch.isfinite(critic(obs, act)).all()
        if task != "spread":  # o_i holds no other agent, so reordering the team's rows relabels the agents
            perm = list(range(1, n)) + [0]
            torch.testing.assert_close(actor(obs[:, perm]), logits[:, perm])
    assert sum(p.numel() for p in actor.parameters()) == n_weights  # nothing grew with n


def test_entity_networks_are_equivariant_in_the_agents():
    """Relabel the agents of a spread world (a new world state, observed afresh): every agent's logits and Q
    move with it, because no weight sees an index."""
    from bnrl.envs.batched import BatchedMPE

    torch.manual_seed(0)
    actor, critic = EntityActor("spread", 5, 8, 8, layers=2), EntityCritic("spread", 5, 8, 8, layers=2)
    env = BatchedMPE("spread", 4, 3, seed=0)
    env.reset()
    obs = env.step(torch.randint(5, (3, 4)))[0]
    pos, vel, lm = env.state()
    perm = [2, 0, 3, 1]
    obs_p = env.set_state(pos[:, perm], vel[:, perm], lm.flip(1))  # agents relabelled, landmarks reversed
    act = F.one_hot(torch.randint(5, (3, 4)), 5).float()
    torch.testing.assert_close(actor(obs_p.float()), actor(obs.float())[:, perm], atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(critic(obs_p.float(), act[:, perm]), critic(obs.float(), act)[:, perm],
                               atol=1e-5, rtol=1e-5)


def test_layout_mismatch_is_a_clear_error(tmp_path):
    train(tiny(tmp_path / "ent", episodes=1, attention="entity"))
    train(tiny(tmp_path / "agt", episodes=1, attention="agent"))
    assert load_checkpoint(tmp_path / "ent")["meta"]["attention"] == "entity"
    both = r"attention='agent' on spread agent-level observations \(18 numbers.*attention='entity'.*entity tokens"
    with pytest.raises(LayoutMismatchError, match=both):
        train(tiny(tmp_path / "agt", episodes=2, attention="entity"))  # resume with the other layout
    with pytest.raises(LayoutMismatchError, match=r"attention='entity' on spread entity tokens.*'agent'.*agent-level"):
        atma.load_policy(tmp_path / "ent", attention="agent")
    with pytest.raises(LayoutMismatchError, match=r"env='spread' on spread entity tokens.*'line'.*line entity tokens"):
        evaluate(tmp_path / "ent", env="line")
    # weights of one layout under a config naming the other: a CheckpointError naming the file, no traceback
    state = torch.load(tmp_path / "agt" / "checkpoint.pt", weights_only=False)
    state["bnrl"]["config"] = json.dumps({**json.loads(state["bnrl"]["config"]), "attention": "entity"})
    torch.save(state, tmp_path / "agt" / "checkpoint.pt")
    with pytest.raises(CheckpointError, match=r"checkpoint.*do not fit the spread entity tokens.*move or delete it"):
        atma.load_policy(tmp_path / "agt")
    # a checkpoint from before the attention option (and before bnrl.io's common format): agent-level
    config = json.loads(state["bnrl"]["config"])
    del config["attention"], config["entity_layers"], state["state"]["meta"]["attention"]
    torch.save({**state["state"], "config": config}, tmp_path / "agt" / "checkpoint.pt")
    _, meta, cfg = atma.load_policy(tmp_path / "agt")
    assert cfg.attention == "agent" and meta["attention"] == "agent"


def test_cli_evaluates_a_spread_run_at_five_agents(tmp_path):
    import subprocess
    import sys

    from typer.testing import CliRunner

    from bnrl.cli import app

    runner = CliRunner()
    trained = runner.invoke(app, ["train", "--env", "spread", "--episodes", "2", "--attention", "entity",
                                  "--out", str(tmp_path / "run"), "--no-progress"])
    assert trained.exit_code == 0, trained.output
    result = runner.invoke(app, ["evaluate", str(tmp_path / "run"), "--agents", "5", "--episodes", "2"])
    assert result.exit_code == 0, result.output
    assert "trained on spread with 3 agents, evaluated with 5: mean return per agent" in result.output
    value = float(result.output.split("mean return per agent ")[1].split()[0])
    assert value == pytest.approx(evaluate(tmp_path / "run", n_agents=5, episodes=2, seed=1000)["return"].mean(),
                                  abs=0.006)
    # an agent-level spread run cannot move, and says so on one line; maddpg has no attention to choose
    assert runner.invoke(app, ["train", "--env", "spread", "--episodes", "1", "--attention", "agent", "--out",
                               str(tmp_path / "agent"), "--no-progress"]).exit_code == 0
    for args, message in ((["evaluate", str(tmp_path / "agent"), "--agents", "5", "--episodes", "1"],
                           "cannot run at that team size"),
                          (["train", "--algo", "maddpg", "--attention", "entity", "--episodes", "1", "--out",
                            str(tmp_path / "m")], "--attention is ATMA's option")):
        proc = subprocess.run([sys.executable, "-m", "bnrl.cli", *args], capture_output=True, text=True,
                              timeout=120)
        errors = [ln for ln in proc.stderr.splitlines() if ln.startswith("error:")]
        assert proc.returncode == 2 and len(errors) == 1 and message in errors[0], proc.stderr
        assert "Traceback" not in proc.stderr
