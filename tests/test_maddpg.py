"""MADDPG (eqs 7-8): a smoke run, determinism, resume, the eq 8 target, eq 7's loss, Gumbel-softmax, the
global actor input, many worlds at the single-environment replay ratio, the replay buffer, config and
checkpoint errors."""

import dataclasses

import numpy as np
import pandas as pd
import pytest
import torch
import torch.nn.functional as F

import bnrl.marl.maddpg as maddpg
from bnrl.errors import ConfigError
from bnrl.marl.actions import actor_loss_eq7, gumbel_softmax_action
from bnrl.marl.atma import ATMAConfig
from bnrl.marl.atma import train as atma_train
from bnrl.marl.checkpoints import load_checkpoint
from bnrl.marl.log import LOG_COLUMNS
from bnrl.marl.maddpg import (
    MADDPGConfig,
    actor_input,
    critic_input,
    critic_target,
    evaluate,
    target_actions,
    train,
)
from bnrl.marl.networks import StackedMLP
from bnrl.marl.replay import ReplayBuffer


def tiny(out, **kw) -> MADDPGConfig:
    base = dict(env="spread", n_agents=3, episodes=3, max_cycles=5, batch_size=8, hidden=8, buffer_size=200,
                update_every=2, learning_starts=8, checkpoint_every=0, out=str(out), progress=False,
                num_envs=2)
    return MADDPGConfig(**(base | kw))


def test_smoke_run_writes_log(tmp_path):
    log = train(tiny(tmp_path / "run"))
    on_disk = pd.read_csv(tmp_path / "run" / "log.csv")
    assert list(on_disk.columns[:4]) == list(LOG_COLUMNS)
    assert len(on_disk) == 3 and on_disk["episode"].tolist() == [0, 1, 2]
    # updates start once 8 transitions are stored: from episode 1 on, every episode has some
    assert np.isfinite(on_disk["return"]).all()
    assert np.isfinite(on_disk.loc[1:, ["critic_loss", "actor_loss"]].to_numpy()).all()
    pd.testing.assert_frame_equal(log, on_disk, check_dtype=False)
    assert (tmp_path / "run" / "checkpoint.pt").exists()


def test_same_seed_same_log(tmp_path):
    a = train(tiny(tmp_path / "a", seed=3))
    b = train(tiny(tmp_path / "b", seed=3))
    c = train(tiny(tmp_path / "c", seed=4))
    pd.testing.assert_frame_equal(a, b)
    assert not a["return"].equals(c["return"])


def _toy_batch(n=3, d=4, A=5, B=6, seed=0):
    rng = np.random.default_rng(seed)
    buf = ReplayBuffer(50, n, d, A)
    for _ in range(20):
        buf.add(rng.normal(size=(n, d)), rng.integers(A, size=n), rng.normal(size=n), rng.normal(size=(n, d)),
                rng.integers(2, size=n))
    return buf.sample(rng, B, n)


def _mlp(net: StackedMLP, k: int, x: torch.Tensor) -> torch.Tensor:
    """Model k of a StackedMLP, by hand."""
    for layer, (w, b) in enumerate(zip(net.weights, net.biases, strict=True)):
        x = x @ w[k] + b[k, 0]
        if layer < len(net.weights) - 1:
            x = torch.relu(x)
    return x


def test_eq8_target_by_hand():
    torch.manual_seed(0)
    n, d, A, gamma = 3, 4, 5, 0.95
    batch = _toy_batch(n, d, A)
    actor, critic = StackedMLP(n, d, A, (7, 7)), StackedMLP(n, n * (d + A), 1, (7, 7))
    y = critic_target(batch, actor, critic, gamma, "local", "greedy")
    L, B = batch["obs"].shape[:2]
    assert y.shape == (n, B)
    for i in range(n):  # learner i
        for b in range(B):
            o_next = batch["next_obs"][i, b]  # (n, d)
            a_next = [F.one_hot(_mlp(actor, j, o_next[j]).argmax(), A).float() for j in range(n)]
            q = _mlp(critic, i, torch.cat([o_next.reshape(-1), *a_next]))[0]
            r, done = batch["rew"][i, b, i], batch["done"][i, b, i]
            expected = r + gamma * (1 - done) * q
            torch.testing.assert_close(y[i, b], expected)

    # sampled a'_j (the default): the same assembly with the one-hot samples the target actors drew
    torch.manual_seed(1)
    y = critic_target(batch, actor, critic, gamma, "local", "sample")
    torch.manual_seed(1)
    a_next = target_actions(actor, batch["next_obs"], "local", "sample")
    assert ((a_next == 0) | (a_next == 1)).all() and (a_next.sum(-1) == 1).all()
    q = critic(critic_input(batch["next_obs"], a_next)).squeeze(-1)
    i = torch.arange(n)
    torch.testing.assert_close(y, batch["rew"][i, :, i] + gamma * (1 - batch["done"][i, :, i]) * q)


def test_gumbel_softmax_action_is_one_hot_with_straight_through_gradient():
    logits = torch.randn(4, 5, requires_grad=True)
    weights = torch.randn(5)
    torch.manual_seed(0)
    a = gumbel_softmax_action(logits)
    assert ((a == 0) | (a == 1)).all() and torch.equal(a.sum(-1), torch.ones(4))
    (a * weights).sum().backward()
    grad_hard = logits.grad.clone()
    assert torch.isfinite(grad_hard).all() and grad_hard.abs().sum() > 0
    logits.grad = None
    torch.manual_seed(0)  # same noise, relaxed sample: straight-through passes exactly its gradient
    (F.gumbel_softmax(logits, hard=False) * weights).sum().backward()
    torch.testing.assert_close(grad_hard, logits.grad)


def test_stacked_mlp_models_are_independent():
    net = StackedMLP(3, 4, 2)
    x = torch.randn(3, 5, 4)
    y = net(x)
    x2 = x.clone()
    x2[1] += 1.0
    y2 = net(x2)
    torch.testing.assert_close(y[[0, 2]], y2[[0, 2]])
    torch.testing.assert_close(y[1], _mlp(net, 1, x[1]))


def test_per_model_clip_and_polyak():
    """Each stacked model's gradient is clipped on its own (one model: the whole tensor); Polyak is a lerp."""
    from bnrl.marl.networks import clip_grad_norm_per_model_, soft_update

    for n_models in (1, 3):
        net = StackedMLP(n_models, 4, 2, (5,))
        grads = [torch.randn_like(p) * 3 for p in net.parameters()]
        for p, g in zip(net.parameters(), grads, strict=True):
            p.grad = g.clone()
        clip_grad_norm_per_model_(net, 0.5)
        for p, g in zip(net.parameters(), grads, strict=True):
            for m in range(n_models):
                norm = g[m].norm()
                torch.testing.assert_close(p.grad[m], g[m] * min(1.0, 0.5 / float(norm)))
    from bnrl.marl.networks import parameters_of

    assert [id(p) for p in parameters_of(net)] == [id(p) for p in net.parameters()]
    target, source = StackedMLP(2, 3, 2), StackedMLP(2, 3, 2)
    before = [p.detach().clone() for p in target.parameters()]
    soft_update(target, source, 0.25)
    for t, b, s in zip(target.parameters(), before, source.parameters(), strict=True):
        torch.testing.assert_close(t, 0.75 * b + 0.25 * s)


def test_checkpoint_from_another_env_or_team_size(tmp_path):
    out = tmp_path / "run"
    train(tiny(out, episodes=2))
    ev = evaluate(out, episodes=2, seed=0)
    assert list(ev.columns) == ["episode", "return"] and len(ev) == 2 and np.isfinite(ev["return"]).all()
    with pytest.raises(ConfigError, match=r"n_agents=3.*n_agents=4"):
        evaluate(out, n_agents=4)
    with pytest.raises(ConfigError, match=r"'spread'.*'line'"):
        train(tiny(out, env="line"))
    with pytest.raises(ConfigError, match=r"n_agents=3.*n_agents=4"):
        train(tiny(out, n_agents=4))
    assert load_checkpoint(out)["meta"]["env"] == "spread"


def test_bad_config():
    with pytest.raises(ConfigError, match="'spread', 'line', 'formation'"):
        train(MADDPGConfig(env="nope", progress=False))
    with pytest.raises(ConfigError, match=">= 2"):
        train(MADDPGConfig(n_agents=1, progress=False))


def test_replay_add_batch_is_add_in_order():
    rng = np.random.default_rng(0)
    rows = [(rng.normal(size=(3, 4)), rng.integers(5, size=3), rng.normal(size=3), rng.normal(size=(3, 4)),
             np.zeros(3)) for _ in range(13)]
    one, many = ReplayBuffer(10, 3, 4, 5), ReplayBuffer(10, 3, 4, 5)
    for r in rows:
        one.add(*r)
    for chunk in (rows[:4], rows[4:11], rows[11:]):  # wraps around the ring
        many.add_batch(*(np.stack(x) for x in zip(*chunk, strict=True)))
    big = ReplayBuffer(10, 3, 4, 5)
    big.add_batch(*(np.stack(x) for x in zip(*rows, strict=True)))  # more rows than capacity
    for buf in (many, big):
        assert (buf.pos, buf.size) == (one.pos, one.size)
        for k in ("obs", "next_obs", "act", "rew", "done"):
            np.testing.assert_array_equal(getattr(buf, k), getattr(one, k))


def test_eq7_actor_loss_by_hand():
    torch.manual_seed(0)
    n, B, A, d = 3, 5, 5, 4
    critic = StackedMLP(n, n * (d + A), 1, (6,))
    obs, buf_act = torch.randn(n, B, n, d), F.one_hot(torch.randint(A, (n, B, n)), A).float()
    logits = torch.randn(n, B, A, requires_grad=True)
    torch.manual_seed(1)
    loss = actor_loss_eq7(logits, buf_act, lambda acts: critic(critic_input(obs, acts)).squeeze(-1), critic, 1e-3)
    torch.manual_seed(1)
    a_i = gumbel_softmax_action(logits)
    for i in range(n):  # learner i: its own action from its logits, the others' from the buffer
        acts = buf_act[i].clone()
        acts[:, i] = a_i[i]
        q = _mlp(critic, i, critic_input(obs[i], acts))[:, 0]
        torch.testing.assert_close(loss[i], -q.mean() + 1e-3 * (logits[i] ** 2).mean())
    loss.sum().backward()
    assert logits.grad.abs().sum() > 0 and all(p.grad is None for p in critic.parameters())
    assert all(p.requires_grad for p in critic.parameters())


def test_global_actor_observation(tmp_path):
    """actor_obs='global': each actor sees all agents' observations, self first (Sec 3.3's spliced input)."""
    out = tmp_path / "global"
    log = train(tiny(out, env="line", actor_obs="global"))
    assert np.isfinite(log["return"]).all()
    w = load_checkpoint(out)["actor"]["weights.0"]
    assert w.shape == (3, 3 * 8, 8)  # n actors, input n * obs_dim (line: 8 numbers each)
    assert np.isfinite(evaluate(out, episodes=2)["return"]).all()
    x = torch.arange(2 * 3 * 2.0).reshape(2, 3, 2)
    torch.testing.assert_close(actor_input(x, "global")[:, 1], torch.cat([x[:, 1], x[:, 0], x[:, 2]], dim=-1))
    with pytest.raises(ConfigError, match="actor_obs"):
        train(tiny(out, env="line", actor_obs="local"))


def test_many_worlds_keep_the_single_environment_replay_ratio(tmp_path, monkeypatch):
    calls = []
    real = maddpg.update
    monkeypatch.setattr(maddpg, "update", lambda *a, **k: calls.append(1) or real(*a, **k))
    logs = {}
    for m in (1, 3):
        calls.clear()
        logs[m] = train(tiny(tmp_path / f"m{m}", episodes=6, num_envs=m))
        logs[m]["updates"] = len(calls)
    assert logs[1]["updates"][0] == logs[3]["updates"][0] == 12  # (30 - 8) / 2 + 1 updates either way
    for log in logs.values():
        assert log["episode"].tolist() == list(range(6)) and log["steps"].tolist() == [5, 10, 15, 20, 25, 30]


def test_bad_config_values_match_atma():
    for kw, match in ((dict(batch_size=8.0), "batch_size"), (dict(num_envs=0), "num_envs"),
                      (dict(hidden=True), "hidden"), (dict(checkpoint_every=-1), "checkpoint_every"),
                      (dict(update_every=0), "update_every"), (dict(learning_starts=2.5), "learning_starts")):
        with pytest.raises(ConfigError, match=match):
            train(MADDPGConfig(progress=False, **kw))
        with pytest.raises(ConfigError, match=match):
            atma_train(ATMAConfig(progress=False, **kw))


# --- the fast implementations against the plain ones they replace ----------------------------------------
def _reference_clip(module, max_norm):
    """Per-tensor, per-model clipping written plainly (the original MADDPG's tf.clip_by_norm per variable)."""
    for p in module.parameters():
        for g in p.grad:
            g.mul_(max_norm / torch.clamp(g.norm(), min=max_norm))


def _reference_update(batch, actor, critic, target_actor, target_critic, actor_opt, critic_opt, cfg):
    """MADDPG's update as first written: torch's F.gumbel_softmax, the spliced critic input in every pass,
    eq 7 by masking the buffer actions, plain per-slice clipping (the optimisers are the caller's)."""
    n = batch["obs"].shape[0]
    i = torch.arange(n)
    with torch.no_grad():
        x = actor_input(batch["next_obs"], cfg.actor_obs).permute(2, 0, 1, 3).reshape(n, n * batch["obs"].shape[1], -1)
        logits = target_actor(x).reshape(n, n, -1, 5).permute(1, 2, 0, 3)
        a_next = (F.one_hot(logits.argmax(-1), 5).float() if cfg.target_action == "greedy"
                  else F.gumbel_softmax(logits, hard=True))
        y = batch["rew"][i, :, i] + cfg.gamma * (1 - batch["done"][i, :, i]) * \
            target_critic(critic_input(batch["next_obs"], a_next)).squeeze(-1)
    critic_loss = ((critic(critic_input(batch["obs"], batch["act"])).squeeze(-1) - y) ** 2).mean(dim=1)
    critic_opt.zero_grad()
    critic_loss.sum().backward()
    _reference_clip(critic, cfg.grad_clip)
    critic_opt.step()
    logits = actor(actor_input(batch["obs"], cfg.actor_obs)[i, :, i])
    mine = torch.eye(n).reshape(n, 1, n, 1)
    acts = mine * F.gumbel_softmax(logits, hard=True).unsqueeze(2) + (1 - mine) * batch["act"]
    for p in critic.parameters():
        p.requires_grad_(False)
    q = critic(critic_input(batch["obs"], acts)).squeeze(-1)
    for p in critic.parameters():
        p.requires_grad_(True)
    actor_loss = -q.mean(dim=1) + cfg.actor_reg * (logits**2).mean(dim=(1, 2))
    actor_opt.zero_grad()
    actor_loss.sum().backward()
    _reference_clip(actor, cfg.grad_clip)
    actor_opt.step()
    for t, s in ((target_actor, actor), (target_critic, critic)):
        for pt, ps in zip(t.parameters(), s.parameters(), strict=True):
            pt.data.mul_(1 - cfg.tau).add_(cfg.tau * ps.data)
    return float(critic_loss.detach().mean()), float(actor_loss.detach().mean())


@pytest.mark.parametrize("actor_obs,target_action", [("local", "sample"), ("global", "sample"), ("local", "greedy")])
def test_update_matches_the_plain_reference(actor_obs, target_action):
    """Same start, same batch, same seed: the update agrees with the plain one to float rounding."""
    import copy

    cfg = MADDPGConfig(actor_obs=actor_obs, target_action=target_action)
    torch.manual_seed(0)
    batch = _toy_batch(n=3, d=4, A=5, B=64)
    nets = maddpg._build(dataclasses.replace(cfg, hidden=16), 4, 5)
    ours = [copy.deepcopy(m) for m in (*nets, *nets)]
    ref = copy.deepcopy(ours)
    our_opts = [maddpg.make_adam(m, cfg.lr) for m in ours[:2]]
    ref_opts = [torch.optim.Adam(m.parameters(), lr=cfg.lr, foreach=False) for m in ref[:2]]
    for k in range(3):
        torch.manual_seed(10 + k)
        mine = maddpg.update(batch, *ours, *our_opts, cfg)
        torch.manual_seed(10 + k)
        theirs = _reference_update(batch, *ref, *ref_opts, cfg)
        np.testing.assert_allclose(mine, theirs, rtol=1e-5)
    for a, b in zip(ours, ref, strict=True):
        for p, q in zip(a.parameters(), b.parameters(), strict=True):
            torch.testing.assert_close(p, q, rtol=1e-5, atol=1e-6)


def test_own_action_q_is_the_critic_on_the_spliced_input():
    from bnrl.marl.maddpg import own_action_q

    torch.manual_seed(0)
    n, B, d, A = 3, 7, 4, 5
    critic = StackedMLP(n, n * (d + A), 1, (6, 6))
    obs, buf_act = torch.randn(n, B, n, d), F.one_hot(torch.randint(A, (n, B, n)), A).float()
    own = torch.softmax(torch.randn(n, B, A), -1).requires_grad_()
    mine = torch.eye(n).reshape(n, 1, n, 1)
    plain = critic(critic_input(obs, mine * own.unsqueeze(2) + (1 - mine) * buf_act)).squeeze(-1)
    fast = own_action_q(critic, critic_input(obs, buf_act), own)
    torch.testing.assert_close(fast, plain)
    w = torch.randn(n, B)
    torch.testing.assert_close(torch.autograd.grad((fast * w).sum(), own)[0],
                               torch.autograd.grad((plain * w).sum(), own)[0])


def test_gumbel_noise_is_torchs_draws():
    from bnrl.marl.actions import gumbel_noise

    like = torch.empty(3, 64, 3, 5).permute(1, 0, 2, 3)  # a non-contiguous view: drawn in logical order
    torch.manual_seed(5)
    theirs, after = -torch.empty_like(like, memory_format=torch.contiguous_format).exponential_().log(), torch.rand(4)
    torch.manual_seed(5)
    assert torch.equal(gumbel_noise(like), theirs) and torch.equal(torch.rand(4), after)


@pytest.mark.parametrize("tau", [1.0, 0.5])
def test_gumbel_softmax_action_is_torchs(tau):
    """Forward: torch's one-hot sample from the same noise; backward: its gradient (softmax's) to rounding."""
    from bnrl.marl.actions import sample_actions

    for shape in ((6, 5), (3, 50, 5), (2, 40, 3, 5)):
        logits = (2 * torch.randn(*shape)).requires_grad_()
        w = torch.randn(*shape)
        torch.manual_seed(1)
        ref = F.gumbel_softmax(logits, tau=tau, hard=True)
        (g_ref,) = torch.autograd.grad((ref * w).sum(), logits)
        torch.manual_seed(1)
        ours = gumbel_softmax_action(logits, tau)
        (g_ours,) = torch.autograd.grad((ours * w).sum(), logits)
        torch.testing.assert_close(ours, ref.detach(), rtol=0, atol=1e-6)
        torch.testing.assert_close(g_ours, g_ref, rtol=1e-5, atol=1e-6)
        torch.manual_seed(2)
        ref_idx = F.gumbel_softmax(logits.detach(), hard=True).argmax(-1)
        torch.manual_seed(2)
        assert torch.equal(sample_actions(logits.detach()), ref_idx)
    tied = torch.tensor([[1e30, 1e30, 0.0, 0.0, 0.0], [0.0, 0.0, 5e30, 5e30, 0.0]])  # the noise cannot split them
    assert torch.equal(gumbel_softmax_action(tied), F.one_hot(torch.tensor([0, 2]), 5).float())


def test_fused_adam_is_torchs_fused_adam_and_loads_foreach_state():
    import copy

    from bnrl.marl.networks import make_adam

    torch.manual_seed(0)
    a = StackedMLP(3, 7, 2, (5,))
    b = copy.deepcopy(a)
    opt_a, opt_b = torch.optim.Adam(a.parameters(), lr=1e-2, fused=True), make_adam(b, 1e-2)
    for _ in range(4):
        opt_a.zero_grad()
        opt_b.zero_grad()
        for p, q in zip(a.parameters(), b.parameters(), strict=True):
            p.grad = torch.randn_like(p)
            q.grad = p.grad.clone()
        opt_a.step()
        opt_b.step()
    for p, q in zip(a.parameters(), b.parameters(), strict=True):
        assert torch.equal(p, q)
    assert opt_a.state_dict()["param_groups"] == opt_b.state_dict()["param_groups"]
    old = torch.optim.Adam(copy.deepcopy(a).parameters(), lr=1e-2, foreach=True)
    for p in old.param_groups[0]["params"]:
        p.grad = torch.ones_like(p)
    old.step()
    resumed = make_adam(copy.deepcopy(a), 1e-2)
    resumed.load_state_dict(old.state_dict())  # a checkpoint written before the fused optimiser
    for p in resumed.param_groups[0]["params"]:
        p.grad = torch.ones_like(p)
    resumed.step()
    assert all(float(s["step"]) == 2 for s in resumed.state.values())


def test_replay_batch_is_the_plain_gather_and_round_trips():
    rng = np.random.default_rng(3)
    buf = ReplayBuffer(30, 3, 4, 5)
    for _ in range(3):  # wraps around the ring
        k = 13
        buf.add_batch(rng.normal(size=(k, 3, 4)), rng.integers(5, size=(k, 3)), rng.normal(size=(k, 3)),
                      rng.normal(size=(k, 3, 4)), rng.integers(2, size=(k, 3)))
    idx = rng.integers(0, len(buf), size=(2, 7))
    got = buf.batch(idx)
    assert torch.equal(got["act"], F.one_hot(torch.from_numpy(buf.act[idx]), 5).float())
    for k in ("obs", "next_obs", "rew", "done"):
        assert got[k].is_contiguous() and torch.equal(got[k], torch.from_numpy(getattr(buf, k)[idx]))
    assert torch.equal(got["obs_act"], critic_input(got["obs"], got["act"]))
    state = buf.state_dict()
    assert {k: (v.dtype, tuple(v.shape)) for k, v in state.items() if torch.is_tensor(v)} == {
        "obs": (torch.float32, (30, 3, 4)), "next_obs": (torch.float32, (30, 3, 4)), "act": (torch.int64, (30, 3)),
        "rew": (torch.float32, (30, 3)), "done": (torch.float32, (30, 3))}
    again = ReplayBuffer(30, 3, 4, 5)
    again.load_state_dict(state)
    for k, v in buf.batch(idx).items():
        assert torch.equal(again.batch(idx)[k], v)
