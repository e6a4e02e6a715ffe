"""MADDPG (eqs 7-8): a smoke run, determinism, resume, the eq 8 target, Gumbel-softmax, checkpoint errors."""

import dataclasses

import numpy as np
import pandas as pd
import pytest
import torch
import torch.nn.functional as F

import bnrl.marl.maddpg as maddpg
from bnrl.errors import ConfigError
from bnrl.marl.common import LOG_COLUMNS, ReplayBuffer, StackedMLP, gumbel_softmax_action, load_checkpoint
from bnrl.marl.maddpg import MADDPGConfig, critic_input, critic_target, evaluate, target_actions, train


def tiny(out, **kw) -> MADDPGConfig:
    base = dict(env="spread", n_agents=3, episodes=3, max_cycles=5, batch_size=8, hidden=8, buffer_size=200,
                update_every=2, learning_starts=8, checkpoint_every=0, out=str(out), progress=False)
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


def test_interrupted_and_resumed_run_gives_the_same_log(tmp_path, monkeypatch):
    cfg = tiny(tmp_path / "whole", episodes=6, checkpoint_every=2)
    whole = train(cfg)

    real_save, calls = maddpg.save_checkpoint, []

    def save_then_die(*args, **kwargs):
        real_save(*args, **kwargs)
        calls.append(1)
        if len(calls) == 2:  # killed right after the checkpoint at episode 4
            raise KeyboardInterrupt

    monkeypatch.setattr(maddpg, "save_checkpoint", save_then_die)
    part = dataclasses.replace(cfg, out=str(tmp_path / "part"))
    with pytest.raises(KeyboardInterrupt):
        train(part)
    assert load_checkpoint(tmp_path / "part")["episode"] == 4
    monkeypatch.setattr(maddpg, "save_checkpoint", real_save)
    resumed = train(part)
    pd.testing.assert_frame_equal(whole, resumed)
    pd.testing.assert_frame_equal(pd.read_csv(tmp_path / "whole" / "log.csv"),
                                  pd.read_csv(tmp_path / "part" / "log.csv"))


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
    with pytest.raises(ConfigError, match="spread, line, formation"):
        train(MADDPGConfig(env="nope", progress=False))
    with pytest.raises(ConfigError, match=">= 2"):
        train(MADDPGConfig(n_agents=1, progress=False))
