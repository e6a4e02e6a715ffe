"""LQ control of the DC servo motor with an unknown gain: regret over T steps, Thompson sampling
against certainty equivalence, both against the oracle, on the same seeds in one run.

For each seed, ``run_lq`` with the defaults a user gets (episodes of 50 steps, one warm-up episode of the
nominal controller plus a probing voltage) plays ``--steps`` plant steps as

* ``psrl``: Thompson-sampling LQ (a posterior draw of (A, B) per episode, its Riccati gain);
* ``ce``: certainty equivalence (the posterior mean's gain), the peer;
* ``oracle``: the LQR gain of the true plant (regret 0 by construction: it is the reference);
* ``psrl_no_warmup``: Thompson sampling from the prior's first draw on (``warmup_episodes=0``), to show
  what the warm-up episode is for.

Regret is against the oracle on the same starts and disturbances (see :mod:`bnrl.bayesrl.lq`). Reported per
agent (mean and standard error over seeds): regret at T; the log-log slope of the mean regret curve over
T in [``--fit-from``, ``--steps``] (default: the last decade, [T/10, T]), raw and after the warm-up episode
(``R(T) - R(T_w)`` against ``T - T_w``; sqrt(T) growth is a slope of 0.5, linear growth a slope of 1), the
latter with a 90% bootstrap interval over seeds; ``late_to_early``, the regret added in the
second half of the run over that added in the first half after the warm-up (0.41 for sqrt(T), 1 for linear);
the relative gain error ``|K - K*| / |K*|`` at 10% of the run and at its end (a controller that stalls keeps
its error); and the ratio of each agent's regret at T to certainty equivalence's.

Cells run through ``bnrl.experiments.run_grid`` (resumable under ``--work``). The longer benchmark, to
T = 100,000 with the lazy-update, oversampling, commissioning and prior variants and the noise-free expected
regret, is ``bnrl bench bayesrl_linear`` (:mod:`bnrl.experiments.bayesrl_linear`). Writes
``benchmarks/results/lq.csv`` (the summary) and ``benchmarks/results/lq_curves.csv`` (mean and standard error
of regret per episode), atomically. Usage: ``python benchmarks/bench_lq.py [--seeds 10] [--steps 10000]
[--variants psrl ce] [--jobs 1] [--quick]``; ``--quick`` runs 2 seeds for 400 steps (a smoke test); another
``--steps`` writes ``lq_T<steps>.csv``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pandas as pd
from _results import results_dir  # benchmarks/_results.py

VARIANTS = {"psrl": {"agent": "psrl"}, "ce": {"agent": "ce"}, "oracle": {"agent": "oracle"},
            "psrl_no_warmup": {"agent": "psrl", "warmup_episodes": 0}}


def lq_cell(cell: dict) -> dict:
    """One run; returns its regret curve and gain error curve (JSON lists, one entry per episode)."""
    from bnrl.bayesrl.lq import LQConfig, lqr_gain, run_lq
    from bnrl.envs.linear_control import DCMotorEnv

    cfg = LQConfig(**VARIANTS[cell["variant"]], episodes=int(cell["episodes"]), seed=int(cell["seed"]))
    frame = run_lq(cfg)
    env = DCMotorEnv(horizon=cfg.horizon)
    k_star = lqr_gain(env.A, env.B, env.Q, env.R)[0].ravel()
    err = np.hypot(frame["K_theta"] - k_star[0], frame["K_omega"] - k_star[1]) / np.linalg.norm(k_star)
    return {"regret_curve": json.dumps(frame["regret"].round(6).tolist()), "gain_error": json.dumps(err.round(6).tolist()),
            "horizon": cfg.horizon, "warmup": cfg.warmup_episodes if cfg.agent != "oracle" else 0}


def summarize(frame: pd.DataFrame, fit_from: int) -> tuple[pd.DataFrame, pd.DataFrame]:
    from bnrl.experiments.bayesrl_linear import loglog_slope

    rows, curves = [], []
    for variant, part in frame.groupby("variant", sort=False):
        reg = np.array([json.loads(c) for c in part["regret_curve"]])  # [seeds, episodes]
        err = np.array([json.loads(c) for c in part["gain_error"]])
        h, w = int(part["horizon"].iloc[0]), int(part["warmup"].iloc[0])
        steps = h * np.arange(1, reg.shape[1] + 1)
        mean, se = reg.mean(0), reg.std(0, ddof=1) / np.sqrt(len(reg)) if len(reg) > 1 else np.zeros(reg.shape[1])
        tail = steps >= fit_from
        after = tail & (steps > h * w)
        base = mean[w - 1] if w > 0 else 0.0
        half, tenth = reg.shape[1] // 2, max(reg.shape[1] // 10, 1)
        early = reg[:, half - 1] - (reg[:, w - 1] if w > 0 else 0.0)
        late = reg[:, -1] - reg[:, half - 1]
        rng = np.random.default_rng(0)
        boot = [loglog_slope(steps[after] - h * w, (r := reg[rng.integers(0, len(reg), len(reg))].mean(0))[after]
                             - (r[w - 1] if w > 0 else 0.0)) for _ in range(200)]
        lo, hi = np.nanquantile(boot, [0.05, 0.95]) if np.isfinite(boot).any() else (np.nan, np.nan)
        rows.append({"agent": variant, "seeds": len(reg), "T": int(steps[-1]), "regret_T": mean[-1], "regret_T_se": se[-1],
                     "slope_raw": loglog_slope(steps[tail], mean[tail]),
                     "slope_after_warmup": loglog_slope(steps[after] - h * w, mean[after] - base),
                     "slope_after_warmup_lo": lo, "slope_after_warmup_hi": hi,
                     "late_to_early": float(late.mean() / early.mean()) if early.mean() > 0 else float("nan"),
                     "gain_error_10pct": float(err[:, tenth - 1].mean()), "gain_error_end": float(err[:, -1].mean()),
                     "worst_seed_regret_T": float(reg[:, -1].max())})
        curves.append(pd.DataFrame({"agent": variant, "episode": np.arange(1, reg.shape[1] + 1), "steps": steps,
                                    "regret_mean": mean, "regret_se": se, "gain_error_mean": err.mean(0)}))
    table = pd.DataFrame(rows)
    ce = table.set_index("agent")["regret_T"].get("ce", np.nan)
    table["regret_T_over_ce"] = table["regret_T"] / ce
    return table, pd.concat(curves, ignore_index=True)


def main(argv=None) -> None:
    from bnrl.experiments import grid, run_grid
    from bnrl.io import atomic_write_frame

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--steps", type=int, default=10_000, help="plant steps per run (a multiple of 50)")
    parser.add_argument("--fit-from", type=int, default=None, help="first T of the log-log fit (default T/10)")
    parser.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    parser.add_argument("--jobs", type=int, default=1)
    parser.add_argument("--quick", action="store_true", help="2 seeds, 400 steps: a smoke test")
    parser.add_argument("--work", type=Path, default=None, help="cells folder (default results/lq_cells)")
    parser.add_argument("--out", type=Path, default=None, help="results folder (default results/, quick: results/quick/)")
    args = parser.parse_args(argv)
    args.out = args.out or results_dir(args.quick)
    args.work = args.work or args.out / "lq_cells"
    seeds, steps, fit_from = (2, 400, 100) if args.quick else (args.seeds, args.steps, args.fit_from)
    fit_from = steps // 10 if fit_from is None else fit_from
    if steps % 50:
        parser.error("--steps must be a multiple of the 50-step episode")
    cells = [{**c, "episodes": steps // 50} for c in grid(variant=args.variants, seed=list(range(seeds)))]
    frame = run_grid(lq_cell, cells, args.work / ("quick" if args.quick else "full"), jobs=args.jobs)
    table, curves = summarize(frame, fit_from)
    name = "lq_quick" if args.quick else ("lq" if steps == 10_000 else f"lq_T{steps}")
    atomic_write_frame(table, args.out / f"{name}.csv", index=False)
    atomic_write_frame(curves, args.out / f"{name}_curves.csv", index=False)
    print(table.to_string(index=False, float_format=lambda v: f"{v:.4g}"))


if __name__ == "__main__":
    main()
