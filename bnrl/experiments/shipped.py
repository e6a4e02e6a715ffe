"""Measured summaries of the full benchmark runs, shipped under ``data/results/`` for the notebooks to plot.

A quick-mode notebook can only afford a smoke run, and a smoke run (8 training episodes, 200 RL iterations)
shows nothing true about the method. So every full benchmark command can write a small summary here with
``--ship``, and the notebooks plot it beside their own smoke run, each labelled as what it is.

A shipped file is a CSV whose first lines are ``# key: value`` comments: the ``command`` that produced it,
the ``date`` (UTC) and the ``machine``, then ordinary CSV. :func:`load_shipped` reads both back; a missing
file is a clear error that names the command which makes it.
"""

from __future__ import annotations

import datetime as _dt
import io
import os
import platform
from pathlib import Path

import pandas as pd

from bnrl.data.repository import data_dir
from bnrl.errors import ConfigError, FileFormatError
from bnrl.experiments.marl import curves
from bnrl.io import atomic_write_text

__all__ = ["load_shipped", "machine_description", "ship_marl", "ship_structure", "shipped_label", "shipped_path",
           "write_shipped"]


def machine_description() -> str:
    """One line naming the machine a benchmark ran on: CPU model, core count, memory, OS and Python."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    mem = ""
    try:
        pages, size = os.sysconf("SC_PHYS_PAGES"), os.sysconf("SC_PAGE_SIZE")
        mem = f", {pages * size / 2**30:.0f} GiB"
    except (ValueError, OSError, AttributeError):
        pass
    return f"{cpu}, {os.cpu_count()} cores{mem}, {platform.system()} {platform.release()}, " \
           f"Python {platform.python_version()}"


#: Environment variable that moves the shipped results folder (tests use it to keep data/ untouched).
RESULTS_DIR_ENV = "BNRL_RESULTS_DIR"


def shipped_path(name: str, root: str | os.PathLike | None = None) -> Path:
    """``data/results/NAME.csv``, or under ``root``, or under ``$BNRL_RESULTS_DIR`` when that is set."""
    if not name or "/" in name or name.startswith("."):
        raise FileFormatError(f"shipped result name {name!r} must be a plain file stem such as 'structure_shd'")
    if root is None:
        root = os.environ.get(RESULTS_DIR_ENV) or data_dir() / "results"
    base = Path(root)
    return base / f"{name}.csv"


def write_shipped(frame: pd.DataFrame, name: str, command: str, root: str | os.PathLike | None = None,
                  note: str | None = None) -> Path:
    """Write ``frame`` as a shipped summary, atomically, with its command, date and machine recorded."""
    header = {"command": command,
              "date": _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M UTC"),
              "machine": machine_description()}
    if note:
        header["note"] = note
    lines = [f"# {k}: {' '.join(str(v).split())}" for k, v in header.items()]
    body = frame.to_csv(index=False, float_format="%.6g")
    return atomic_write_text(shipped_path(name, root), "\n".join(lines) + "\n" + body)


def load_shipped(name: str, root: str | os.PathLike | None = None) -> tuple[pd.DataFrame, dict[str, str]]:
    """The shipped summary ``name`` and its header (``command``, ``date``, ``machine``)."""
    path = shipped_path(name, root)
    if not path.exists():
        raise FileFormatError(f"no shipped result {path}: run the full benchmark with --ship to make it")
    meta: dict[str, str] = {}
    rows: list[str] = []
    for line in path.read_text().splitlines(keepends=True):
        if not rows and line.startswith("# "):
            key, _, value = line[2:].partition(":")
            meta[key.strip()] = value.strip()
        else:
            rows.append(line)
    if "command" not in meta:
        raise FileFormatError(f"{path} has no '# command:' header; regenerate it with the benchmark's --ship")
    return pd.read_csv(io.StringIO("".join(rows))), meta


def shipped_label(meta: dict[str, str]) -> str:
    """A plot caption for a shipped result: what ran, when, and where."""
    return f"full run: `{meta['command']}` ({meta.get('date', '?')}; {meta.get('machine', '?')})"


#: Columns of the Fig 9/10 grid kept in ``structure_shd.csv`` (one row per cell: small enough to ship).
STRUCTURE_COLUMNS = ("noise", "method", "score", "seed", "shd", "tpr", "fdr", "seconds", "bic_gap", "bic_equal_gap")


def ship_structure(frame: pd.DataFrame, command: str, root=None) -> Path:
    """Ship the Fig 9/10 grid's per-cell SHD (what notebooks 02 and 03 draw as box plots)."""
    keep = [c for c in STRUCTURE_COLUMNS if c in frame]
    return write_shipped(frame[keep].sort_values(["noise", "method", "seed"]), "structure_shd", command, root)


def ship_marl(out, command: str, transfer: bool = False, every: int = 50, root=None, n_agents: int = 3
              ) -> list[Path]:
    """Ship the Figs 11-13 grid: seed-wise return curves (100-episode rolling mean, every ``every``-th
    episode) at the grid's team size ``n_agents``, the summary, and the transfer table when the grid made one.

    ``results.csv`` also lists the ATMA runs trained at the transfer sizes (seed 0 at N = 4, 5, 6); they are
    left out of the curves, whose columns are seeds at one team size."""
    out = Path(out)
    frame = pd.read_csv(out / "results.csv")
    frame = frame[frame.n_agents == n_agents]
    if frame.empty:
        raise ConfigError(f"{out / 'results.csv'} has no runs with n_agents={n_agents}; pass the grid's --agents")
    rows = []
    for (env, algo), stack in curves(out / "runs", frame).items():
        sub = stack.iloc[every - 1 :: every] if len(stack) >= every else stack.iloc[-1:]
        for seed in sub.columns:
            rows.append(pd.DataFrame({"env": env, "algo": algo, "seed": int(seed), "episode": sub.index,
                                      "return": sub[seed].to_numpy()}))
    paths = [write_shipped(pd.concat(rows, ignore_index=True), "marl_curves", command, root),
             write_shipped(pd.read_csv(out / "summary.csv"), "marl_summary", command, root)]
    if transfer and (out / "transfer.csv").exists():
        paths.append(write_shipped(pd.read_csv(out / "transfer.csv"), "marl_transfer", command, root))
    return paths
