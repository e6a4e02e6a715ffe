"""BatchedMPE against mpe2: the same states and actions give the same trajectories, rewards and observations;
the PettingZoo ParallelEnvs agree with it; resets, seeds, auto-reset, exact matching; bad input; the benchmark."""

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch
from scipy.optimize import linear_sum_assignment

import bnrl.envs.batched as batched
from bnrl.envs.batched import MAX_AGENTS, BatchedMPE, obs_dim
from bnrl.envs.mpe import make_env, stack_obs
from bnrl.errors import ConfigError

EPISODES = 1000
"""Episodes per (task, N) in the exactness test, all stepped at once on the batched side."""
STEPS = 5
"""Steps per episode there: mpe2 steps one world at a time (~0.2-0.7 ms a step), so 1,000 episodes of the
full 25 steps at 9 (task, N) pairs would take minutes; half of the episodes start crowded and moving, so
contacts and collisions happen within these steps. Full 25-step episodes are checked through the
ParallelEnv test below."""
F32_ULP = 2.0**-23  # one unit in the last place of a float32 relative to its value


def _mpe2_world(task: str, n: int):
    """mpe2's own environment object (below the PettingZoo wrappers): scenario, world and reward code."""
    return make_env(task, n).aec_env.unwrapped


def _mpe2_episodes(task: str, n: int, episodes: int, steps: int, rng: np.random.Generator):
    """Run mpe2 from ``episodes`` initial states (mpe2's reset with seed k; odd k crowded into a fifth of the
    square and given random velocities) under uniform random actions; return the states and what mpe2 did."""
    raw = _mpe2_world(task, n)
    L = len(raw.world.landmarks)
    init = {k: np.zeros((episodes, c, 2)) for k, c in (("pos", n), ("vel", n), ("lm", L))}
    acts = rng.integers(5, size=(steps, episodes, n))
    pos, vel = np.zeros((steps, episodes, n, 2)), np.zeros((steps, episodes, n, 2))
    rew = np.zeros((steps, episodes, n))
    obs = np.zeros((steps, episodes, n, obs_dim(task, n)), np.float32)
    for e in range(episodes):
        raw.reset(seed=e)
        agents = raw.world.agents
        if e % 2:
            for a in agents:
                a.state.p_pos = a.state.p_pos * 0.2
                a.state.p_vel = rng.normal(size=2)
        init["pos"][e] = [a.state.p_pos for a in agents]
        init["vel"][e] = [a.state.p_vel for a in agents]
        init["lm"][e] = [lm.state.p_pos for lm in raw.world.landmarks]
        for t in range(steps):
            raw.current_actions = [int(x) for x in acts[t, e]]
            raw._execute_world_step()  # mpe2's step of the world and its rewards, as env.step runs it
            pos[t, e] = [a.state.p_pos for a in agents]
            vel[t, e] = [a.state.p_vel for a in agents]
            rew[t, e] = [raw.rewards[a.name] for a in agents]
            obs[t, e] = [raw.observe(a.name) for a in agents]
    return init, acts, pos, vel, rew, obs


def _assert_obs_match(ours: torch.Tensor, theirs: np.ndarray) -> None:
    """Our float64 observations rounded to float32 agree with mpe2's float32 ones to one float32 ulp."""
    np.testing.assert_allclose(ours.to(torch.float32).numpy(), theirs, rtol=F32_ULP, atol=1e-12)


@pytest.mark.parametrize("n", [3, 4, 6])
@pytest.mark.parametrize("task", ["spread", "line", "formation"])
def test_matches_mpe2_from_the_same_states(task, n):
    rng = np.random.default_rng(n)
    init, acts, pos, vel, rew, obs = _mpe2_episodes(task, n, EPISODES, STEPS, rng)
    env = BatchedMPE(task, n, EPISODES)
    first = env.set_state(*(torch.from_numpy(init[k]) for k in ("pos", "vel", "lm")))
    assert first.shape == (EPISODES, n, obs_dim(task, n)) and first.dtype == torch.float64
    contact = 0.0
    for t in range(STEPS):
        o, r, done = env.step(torch.from_numpy(acts[t]))
        p, v, _ = env.state()
        np.testing.assert_allclose(p.numpy(), pos[t], rtol=0, atol=1e-9)
        np.testing.assert_allclose(v.numpy(), vel[t], rtol=0, atol=1e-9)
        np.testing.assert_allclose(r.numpy(), rew[t], rtol=0, atol=1e-9)
        _assert_obs_match(o, obs[t])
        assert not done.any()
        gap = (p.unsqueeze(2) - p.unsqueeze(1)).norm(dim=-1) + torch.eye(n) * 10
        contact = max(contact, float((gap < 2 * batched.AGENT_SIZE[task]).any(-1).any(-1).double().mean()))
    assert contact > 0.05  # the contact force and (spread) the collision penalty were exercised
    if task == "spread":  # agents of one world get different rewards only through the collision penalty
        assert (rew.max(-1) != rew.min(-1)).mean() > 0.01


@pytest.mark.parametrize("task, n", [("spread", 3), ("spread", 4), ("line", 3), ("formation", 4)])
def test_pettingzoo_parallel_env_and_batched_agree(task, n):
    """The user-facing ParallelEnv (bnrl.envs.mpe.make_env) and BatchedMPE, over whole 25-step episodes."""
    episodes, rng = 12, np.random.default_rng(0)
    env = make_env(task, n)
    agents, raw = env.possible_agents, env.aec_env.unwrapped
    starts, trace = [], []
    acts = rng.integers(5, size=(25, episodes, n))
    for e in range(episodes):
        o, _ = env.reset(seed=100 + e)
        w = raw.world
        starts.append([np.array([a.state.p_pos for a in w.agents]), np.array([a.state.p_vel for a in w.agents]),
                       np.array([lm.state.p_pos for lm in w.landmarks])])
        rows = [(stack_obs(o, agents), None, False)]
        for t in range(25):
            o, r, term, trunc, _ = env.step({a: int(acts[t, e, i]) for i, a in enumerate(agents)})
            assert not any(term.values())
            rows.append((stack_obs(o, agents), np.array([r[a] for a in agents]), all(trunc.values())))
        assert env.agents == []
        trace.append(rows)
    ours = BatchedMPE(task, n, episodes)
    o = ours.set_state(*(torch.from_numpy(np.stack([s[k] for s in starts])) for k in range(3)))
    _assert_obs_match(o, np.stack([tr[0][0] for tr in trace]))
    for t in range(25):
        o, r, done = ours.step(torch.from_numpy(acts[t]))
        _assert_obs_match(o, np.stack([tr[t + 1][0] for tr in trace]))
        np.testing.assert_allclose(r.numpy(), np.stack([tr[t + 1][1] for tr in trace]), rtol=0, atol=1e-9)
        assert done.tolist() == [tr[t + 1][2] for tr in trace]
    with pytest.raises(ConfigError, match="reset"):
        ours.step(torch.zeros(episodes, n, dtype=torch.int64))


@pytest.mark.parametrize("n", [2, 3, 4, 5, 6, 8])  # 300 worlds: all assignments up to 4, slot subsets from 5
def test_matching_is_the_optimal_assignment(n, monkeypatch):
    monkeypatch.setattr(batched, "_MATCH_CHUNK", 1000)  # several blocks of worlds
    env = BatchedMPE("formation", n, 300, seed=0)
    d = torch.rand(300, n, n, dtype=torch.float64, generator=torch.Generator().manual_seed(n)) * 3
    got = env._matched_reward(d.permute(1, 2, 0).contiguous().numpy())  # [agent, slot, world] in
    clipped = 0
    for e in range(300):
        ri, ci = linear_sum_assignment(d[e].numpy())
        matched = d[e].numpy()[ri, ci]
        np.testing.assert_allclose(got[e], -np.mean(np.clip(matched, 0, 2)), rtol=0, atol=1e-12)
        clipped += (matched > 2).any()
    assert env._by_subsets == (n >= 5) and clipped > 5  # the clip at 2 was exercised


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_softplus_is_logaddexp(dtype):
    """The vectorised softplus of large batches equals np.logaddexp(0, x) (mpe2's) within an ulp, and is
    exactly 0 wherever that is, over contacts, near misses and far pairs (down into the subnormal range)."""
    env = BatchedMPE("spread", 3, 1, dtype={np.float64: torch.float64, np.float32: torch.float32}[dtype])
    x = np.concatenate([np.linspace(-2000, 400, 200_001), -np.logspace(-8, 3, 1000), [0.0]]).astype(dtype)
    got, want = env._softplus(x), np.logaddexp(dtype(0), x)
    assert got.dtype == dtype and ((got == 0) == (want == 0)).all() and (want == 0).any()
    tail = float(np.finfo(dtype).tiny) * math.exp(50)  # |x| is capped where exp(-|x|) falls to this
    normal = want > 2 * tail
    assert normal.sum() > 30_000 and (~normal & (want > 0)).any()  # both regimes are tested
    np.testing.assert_allclose(got[normal], want[normal], rtol=2 * np.finfo(dtype).eps, atol=0)
    assert (got[~normal] <= 2 * tail).all()


def test_returned_tensors_are_the_callers_own():
    env = BatchedMPE("spread", 3, 300, seed=0)  # large enough for the vectorised paths
    o0 = env.reset()
    kept = [o0.clone()]
    p0, v0, l0 = env.state()
    o1, r1, d1 = env.step(torch.randint(5, (300, 3), generator=torch.Generator().manual_seed(0)))
    kept += [o1.clone(), r1.clone(), d1.clone()]
    env.step(torch.randint(5, (300, 3), generator=torch.Generator().manual_seed(1)))
    for before, after in zip(kept, [o0, o1, r1, d1], strict=True):
        assert torch.equal(before, after)
    assert not torch.equal(env.state()[0], p0) and (v0 == 0).all() and torch.equal(env.state()[2], l0)
    assert o1.is_contiguous() and r1.is_contiguous() and r1.dtype == torch.float64 and d1.dtype == torch.bool


def test_reset_draws_mpe2s_initial_states_and_seeds_them():
    for task in ("spread", "line", "formation"):
        env = BatchedMPE(task, 4, 500, seed=1)
        o = env.reset()
        pos, vel, lm = env.state()
        assert o.shape == (500, 4, obs_dim(task, 4)) and (vel == 0).all()
        assert pos.abs().max() <= 1 and pos.std() > 0.4
        if task == "line":
            assert torch.allclose((lm[:, 1] - lm[:, 0]).norm(dim=-1), torch.tensor(1.25, dtype=torch.float64))
            assert lm[:, 0].abs().max() <= 0.25 and lm[:, 1].abs().max() < 1
        if task == "formation":
            assert lm.abs().max() <= 0.5
        torch.testing.assert_close(BatchedMPE(task, 4, 500, seed=1).reset(), o)
        assert not torch.equal(BatchedMPE(task, 4, 500, seed=2).reset(), o)
    before = torch.get_rng_state()
    assert not torch.equal(BatchedMPE("line", 3, 50).reset(), BatchedMPE("line", 3, 50).reset())  # seed=None
    assert torch.equal(torch.get_rng_state(), before)  # ... without touching torch's global generator
    assert obs_dim("spread", 3) == 18 and obs_dim("line", 6) == 8 and obs_dim("formation", 5) == 6


def test_auto_reset_and_float32():
    env = BatchedMPE("spread", 3, 8, seed=0, max_cycles=3, auto_reset=True)
    env.reset()
    for t in range(3):
        o, r, done = env.step(torch.randint(5, (8, 3)))
        assert done.all() == (t == 2) and r.shape == (8, 3)
    assert env.steps == 0 and (env.state()[1] == 0).all()  # a fresh episode began
    assert not torch.equal(env.final_obs, o)
    torch.testing.assert_close(o, env.observe())
    a, b = BatchedMPE("line", 3, 16, seed=4), BatchedMPE("line", 3, 16, seed=4, dtype=torch.float32)
    a.reset(), b.reset()
    for _ in range(10):
        acts = torch.randint(5, (16, 3))
        (oa, ra, _), (ob, rb, _) = a.step(acts), b.step(acts)
    assert ob.dtype == torch.float32
    torch.testing.assert_close(ob.double(), oa, atol=1e-4, rtol=0)
    torch.testing.assert_close(rb.double(), ra, atol=1e-4, rtol=0)


def test_bad_input():
    env = BatchedMPE("spread", 3, 4, seed=0)
    env.reset()
    with pytest.raises(ConfigError, match=r"shape \[num_envs, n_agents\] = \[4, 3\]"):
        env.step(torch.zeros(4, 2, dtype=torch.int64))
    with pytest.raises(ConfigError, match="int64.*long"):
        env.step(torch.zeros(4, 3))
    with pytest.raises(ConfigError, match=r"0\.\.4.*from 0 to 5"):
        env.step(torch.tensor([[0, 1, 2]] * 3 + [[5, 0, 0]]))
    with pytest.raises(ConfigError, match="from -1"):
        env.step(-torch.ones(4, 3, dtype=torch.int64))
    with pytest.raises(ConfigError, match="torch tensor"):
        env.step(np.zeros((4, 3), np.int64))
    with pytest.raises(ConfigError, match="landmark_pos.*\\[4, 3, 2\\]"):
        env.set_state(torch.zeros(4, 3, 2), torch.zeros(4, 3, 2), torch.zeros(4, 2, 2))
    with pytest.raises(ConfigError, match="agent_vel"):
        env.set_state(torch.zeros(4, 3, 2), torch.zeros(3, 3, 2), torch.zeros(4, 3, 2))
    with pytest.raises(ConfigError, match="finite"):
        env.set_state(torch.full((4, 3, 2), float("nan")), torch.zeros(4, 3, 2), torch.zeros(4, 3, 2))
    for args, match in ((("tag", 3, 4), "'spread', 'line', 'formation'"), (("spread", 1, 4), ">= 2"),
                        (("line", MAX_AGENTS + 1, 4), f"at most {MAX_AGENTS}"), (("line", 3, 0), "num_envs"),
                        (("line", 3, 2.5), "num_envs")):
        with pytest.raises(ConfigError, match=match):
            BatchedMPE(*args)
    with pytest.raises(ConfigError, match="dtype"):
        BatchedMPE("line", 3, 2, dtype=torch.int64)
    with pytest.raises(ConfigError, match="max_cycles"):
        BatchedMPE("line", 3, 2, max_cycles=0)


def test_bench_envs_quick(tmp_path):
    root = Path(__file__).resolve().parents[1]
    out = tmp_path / "envs.csv"
    run = subprocess.run([sys.executable, str(root / "benchmarks" / "bench_envs.py"), "--quick", "--out", str(out),
                          "--train-episodes", "20"], capture_output=True, text=True, timeout=300, cwd=root)
    assert run.returncode == 0, run.stderr
    frame = pd.read_csv(out)
    assert {"task", "impl", "num_envs", "env_steps_per_s", "us_per_step", "ratio_vs_mpe2", "cpu_env_steps_per_s",
            "cpu_us_per_step", "cpu_ratio_vs_mpe2", "torch_threads", "load_avg_1min"} <= set(frame.columns)
    assert set(frame.impl) == {"mpe2", "batched"} and (frame.env_steps_per_s > 0).all()
    assert (frame.cpu_env_steps_per_s > 0).all()
    np.testing.assert_allclose(frame.us_per_step, frame.num_envs / frame.env_steps_per_s * 1e6)
    mpe2 = frame[frame.impl == "mpe2"]
    assert (mpe2.ratio_vs_mpe2 == 1.0).all() and (mpe2.cpu_ratio_vs_mpe2 == 1.0).all()
    train = pd.read_csv(tmp_path / "envs_train.csv")
    assert sorted(train.num_envs) == [1, 16] and (train.seconds > 0).all() and train.final_return.notna().all()
    # 20 quick episodes store 500 transitions, under ATMA's learning_starts (2,500): no update yet
    assert (train.updates == 0).all() and (train.update_cpu_seconds == 0).all()
    assert {"update_cpu_share", "speedup_ceiling_cpu", "speedup_cpu_seconds", "update_ms_budget",
            "update_cpu_ms", "other_cpu_seconds"} <= set(train.columns)


def test_bench_update_timer_counts_atmas_updates(tmp_path, monkeypatch):
    import bnrl.marl.atma as atma

    monkeypatch.syspath_prepend(str(Path(__file__).resolve().parents[1] / "benchmarks"))
    import bench_envs

    original = atma.update
    with bench_envs.UpdateTimer() as timer:
        atma.train(atma.ATMAConfig(episodes=3, learning_starts=25, num_envs=1, out=str(tmp_path), progress=False,
                                   checkpoint_every=0))
    assert timer.calls == 3 and timer.cpu_seconds > 0  # one update per 25-step episode, from the first on
    assert atma.update is original


def test_eightfold_budget_is_the_bound_on_one_updates_cost(monkeypatch):
    monkeypatch.syspath_prepend(str(Path(__file__).resolve().parents[1] / "benchmarks"))
    import bench_envs

    # single env: 100 s of which 40 s in 1,000 updates (other 60 s); default: 50 s of which 40 s in updates
    frame = pd.DataFrame({"seed": [0, 0], "num_envs": [1, 16], "cpu_seconds": [100.0, 50.0],
                          "update_cpu_seconds": [40.0, 40.0], "updates": [1000, 1000]})
    out = bench_envs.eightfold_budget(frame, target=2.0)
    np.testing.assert_allclose(out.other_cpu_seconds, [60.0, 10.0])
    np.testing.assert_allclose(out.update_cpu_ms, [40.0, 40.0])
    u = out.update_ms_budget.iloc[1] / 1e3  # (60 - 2 * 10) / (1 * 1000) s = 40 ms: exactly 2x at 40 ms
    assert np.isnan(out.update_ms_budget.iloc[0]) and u == pytest.approx(0.040)
    assert (60 + 1000 * u) / (10 + 1000 * u) == pytest.approx(2.0)
    # 8x with these collection costs is out of reach even with free updates: the budget is negative
    assert bench_envs.eightfold_budget(frame).update_ms_budget.iloc[1] < 0
