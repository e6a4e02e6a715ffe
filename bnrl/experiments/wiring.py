"""The structure-update benchmark of Sec 3.4: one cell, the grid, and its summaries.

``wiring_cell({"controller", "seed", "wiring", "episodes", ...})`` runs :func:`bnrl.control.coupled.run_coupled`
and keeps its per-episode SHD and return curves (as JSON text, so the cell stays one row).
:func:`run_wiring_benchmark` runs every controller x seed through :func:`bnrl.experiments.run_grid`
(resumable, atomic) and writes ``results.csv``, ``curves.csv`` (one row per controller, seed and episode),
``shd.csv`` (the learnt controller's SHD per seed and episode) and ``summary.csv``: per controller the mean
return over all episodes and the last ``tail``, the share of the gap from the uncoupled rule to the oracle
that it closes (peers of the same run and seeds; NaN where that gap is under :data:`MIN_GAP` per agent, a wiring
the uncoupled rule already copes with, whose ratio would be noise), and for the learnt controller the episode (1-based: after
how many episodes) its SHD first reached 0 and the episode from which it stayed 0, per seed.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

from bnrl.checks import check_choice, check_names
from bnrl.experiments import grid, run_grid
from bnrl.io import atomic_write_frame

#: The smallest uncoupled-to-oracle return gap (per agent) that ``gap_closed`` is reported for.
MIN_GAP = 0.5


def wiring_cell(cell: dict) -> dict:
    """One run of the coupled loop, reduced (module docstring)."""
    from bnrl.control.coupled import run_coupled  # deferred: loads gymnasium, pettingzoo, scipy and torch

    keys = ("wiring", "fault_prob", "episodes", "relearn_every", "n_iterations", "max_cycles", "decision",
            "switch_at", "switch_to", "detect")
    run = run_coupled(controller=cell["controller"], seed=int(cell["seed"]),
                      **{k: cell[k] for k in keys if k in cell})
    f = run.frame
    switch = {}
    if cell.get("switch_at") is not None:  # a wiring that changes: how long until the loop has it again
        at = int(cell["switch_at"])
        after = f["shd"].to_numpy(dtype=float)[at:]
        back = next((int(i) for i in range(len(after)) if np.all(after[i:] == 0)), None)
        switch = {"return_after": float(f["return"].iloc[at:].mean()),
                  "detected_at": float(f.episode[f.detected & (f.episode >= at)].min() - at + 1)
                  if (f.detected & (f.episode >= at)).any() else float("nan"),
                  "false_alarms": int(f.detected.iloc[:at].sum()),
                  "recover_episodes": float(back + 1) if back is not None else float("nan")}
    tail = f.iloc[-int(cell.get("tail", 10)):]
    shd = f["shd"].to_numpy(dtype=float)
    zero = np.flatnonzero(shd == 0)
    stays = next((int(i) for i in range(len(shd)) if np.all(shd[i:] == 0)), None)
    return {"return_all": float(f["return"].mean()), "return_tail": float(tail["return"].mean()),
            "on_target_tail": float(tail["on_target"].mean()), "final_shd": float(shd[-1]),
            "shd_zero_at": float(zero[0] + 1) if zero.size else float("nan"),
            "shd_zero_from": float(stays + 1) if stays is not None else float("nan"),
            "curve": json.dumps({"shd": [None if np.isnan(v) else v for v in shd.tolist()],
                                 "return": f["return"].tolist(), "on_target": f["on_target"].tolist()}), **switch}


def run_wiring_benchmark(out, controllers=None, seeds=(0, 1, 2, 3, 4), episodes: int = 50, wiring: str = "coupled",
                         fault_prob: float = 0.1, relearn_every: int = 5, n_iterations: int = 200,
                         max_cycles: int = 25, tail: int = 10, jobs: int = 2, backend: str = "local",
                         progress: bool = True, decision: str = "map", switch_at: int | None = None,
                         switch_to: str = "mirrored", detect: bool = False) -> dict[str, pd.DataFrame]:
    """Every controller x seed cell (resumable under ``out``); returns and writes the frames of the module
    docstring (``results``, ``curves``, ``shd``, ``summary``). ``decision``: Step 8's rule (map or eu,
    :data:`bnrl.control.coupled.DECISIONS`) of every controller. ``switch_at``/``switch_to``: the wiring
    changes to ``switch_to`` at that episode (``detect``: the loops watch for it, see
    :class:`bnrl.control.coupled.CoupledConfig`); each cell then also reports ``return_after`` (mean return
    from the switch on), ``detected_at`` (episodes after the switch until it was detected, 1 = the first),
    ``false_alarms`` (detections before it) and ``recover_episodes`` (episodes from the switch until the SHD to
    the new wiring is 0 for good, 1 = the switch episode itself; NaN: never within the run)."""
    from bnrl.control.coupled import (  # deferred: loads gymnasium, pettingzoo, scipy and torch
        COUPLED_CONTROLLERS,
        DECISIONS,
    )

    controllers = list(controllers or COUPLED_CONTROLLERS)
    check_names("controller(s)", controllers, COUPLED_CONTROLLERS)
    check_choice("decision", decision, DECISIONS)
    fixed = {"wiring": wiring, "fault_prob": float(fault_prob), "episodes": int(episodes),
             "relearn_every": int(relearn_every), "n_iterations": int(n_iterations), "max_cycles": int(max_cycles),
             "tail": int(tail), **({} if decision == "map" else {"decision": decision}),
             **({} if switch_at is None else {"switch_at": int(switch_at), "switch_to": switch_to,
                                              "detect": bool(detect)})}
    cells = [{**c, **fixed} for c in grid(controller=controllers, seed=list(seeds))]
    results = run_grid(wiring_cell, cells, Path(out), jobs=jobs, backend=backend, progress=progress)
    curves = wiring_curves(results)
    frames = {"results": results.drop(columns="curve"), "curves": curves,
              "shd": curves[curves.controller == "learnt"][["seed", "episode", "shd"]].reset_index(drop=True),
              "summary": summarize_wiring(results)}
    for name, frame in frames.items():
        atomic_write_frame(frame, Path(out) / f"{name}.csv", index=False)
    return frames


def shipped_stem(wiring: str = "coupled", decision: str = "map", switch_at: int | None = None,
                 detect: bool = False) -> str:
    """The stem ``bench_wiring.py --ship`` writes its summaries under (``<stem>_summary``, ``<stem>_curves``):
    ``wiring`` for the default run (coupled wiring, MAP), with a suffix per setting that differs, so that a run
    with other settings does not overwrite the one notebook 05 reads."""
    parts = ["wiring"] + ([wiring] if wiring != "coupled" else []) + ([decision] if decision != "map" else [])
    if switch_at is not None:
        parts.append("switch_detect" if detect else "switch")
    return "_".join(parts)


def wiring_curves(results: pd.DataFrame) -> pd.DataFrame:
    """The cells' curves as one long frame: ``controller, seed, episode`` (1-based), ``shd, return, on_target``."""
    rows = []
    for r in results.itertuples(index=False):
        c = json.loads(r.curve)
        for ep, (s, ret, hit) in enumerate(zip(c["shd"], c["return"], c["on_target"], strict=True)):
            rows.append({"controller": r.controller, "seed": r.seed, "episode": ep + 1,
                         "shd": np.nan if s is None else s, "return": ret, "on_target": hit})
    return pd.DataFrame(rows)


def summarize_wiring(results: pd.DataFrame) -> pd.DataFrame:
    """Per controller, over seeds: returns, the uncoupled-to-oracle gap closed, SHD and when it reached 0."""
    table = results.groupby("controller", sort=False).agg(
        return_all=("return_all", "mean"), return_tail=("return_tail", "mean"), return_sd=("return_tail", "std"),
        on_target_tail=("on_target_tail", "mean"), final_shd=("final_shd", "mean"),
        shd_zero_at=("shd_zero_at", "mean"), shd_zero_from_max=("shd_zero_from", "max"),
        seeds=("seed", "nunique")).reset_index()
    per_seed = results.sort_values("seed").groupby("controller", sort=False)
    table["shd_zero_at_per_seed"] = [" ".join("-" if np.isnan(v) else str(int(v)) for v in per_seed.get_group(c)[
        "shd_zero_at"]) for c in table.controller]
    table["seeds_reaching_0"] = [int(per_seed.get_group(c)["shd_zero_at"].notna().sum()) for c in table.controller]
    ret = table.set_index("controller")
    for col in ("return_tail", "return_all"):
        lo = ret[col].get("uncoupled", np.nan)
        hi = ret[col].get("oracle", np.nan)
        suffix = "" if col == "return_tail" else "_all"
        table[f"gap_closed{suffix}"] = [(v - lo) / (hi - lo) if abs(hi - lo) >= MIN_GAP else np.nan for v in table[col]]
    # the price of learning: the oracle's mean return over all episodes minus the controller's
    table["regret_per_episode"] = ret["return_all"].get("oracle", np.nan) - table["return_all"]
    if "recover_episodes" in results:  # a wiring that changed within the run
        for col, how in (("return_after", "mean"), ("detected_at", "mean"), ("false_alarms", "sum")):
            table[col] = [per_seed.get_group(c)[col].agg(how) for c in table.controller]
        table["recover_episodes_per_seed"] = [" ".join("-" if np.isnan(v) else str(int(v)) for v in per_seed.get_group(
            c)["recover_episodes"]) for c in table.controller]
        table["recover_episodes_max"] = [per_seed.get_group(c)["recover_episodes"].max(skipna=False)
                                         for c in table.controller]
    return table
