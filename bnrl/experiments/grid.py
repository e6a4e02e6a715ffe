"""Run a function over a grid of parameter cells: a local process pool by default, Ray to spread a sweep.

Each cell is a dict of parameters; ``fn(cell) -> dict`` returns its results (plain numbers and strings).
Every finished cell is written at once, atomically, to ``out/cells/<key>.json`` (the key is a digest of
its parameters), so an interrupted sweep loses only the cells in flight and a re-run skips finished cells.
``out/results.csv`` collects all cells in grid order. The backend changes where cells run, never what they
compute: ``fn`` must seed itself from the cell's parameters (tests check local == Ray).
"""

from __future__ import annotations

import hashlib
import itertools
import json
import os
from collections.abc import Callable, Iterable, Mapping
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import pandas as pd
from tqdm.auto import tqdm

from bnrl.checks import check_choice, check_int
from bnrl.errors import ConfigError
from bnrl.io import atomic_write_frame, atomic_write_text

BACKENDS = ("local", "ray")


def grid(**axes: Iterable) -> list[dict]:
    """The Cartesian product of named axes as a list of cells: ``grid(seed=[0, 1], noise=["a", "b"])``."""
    names = list(axes)
    return [dict(zip(names, values, strict=True)) for values in itertools.product(*(list(axes[n]) for n in names))]


def cell_key(cell: Mapping) -> str:
    """A stable file-name-safe digest of a cell's parameters (order of keys does not matter)."""
    text = json.dumps(dict(cell), sort_keys=True, default=str)
    return hashlib.sha1(text.encode()).hexdigest()[:16]


def bench_options(quick_options: Mapping, quick: bool, **given) -> dict:
    """The keyword arguments a ``bnrl bench`` front end passes to its grid: the options the user gave (None: not
    given) over the smoke run's (``quick_options``, when ``quick``). What neither names keeps the grid
    function's own default, the published grid's setting, so each default lives in one place."""
    return {**(dict(quick_options) if quick else {}), **{k: v for k, v in given.items() if v is not None}}


def _run_one(fn: Callable[[dict], dict], cell: dict) -> dict:
    result = fn(dict(cell))
    if not isinstance(result, Mapping):
        raise ConfigError(f"the grid function must return a dict of results, got {type(result).__name__}")
    clash = sorted(set(result) & set(cell))
    if clash:
        raise ConfigError(f"result keys {clash} repeat cell parameters; rename them")
    return {**cell, **result}


def run_grid(fn: Callable[[dict], dict], cells: list[Mapping], out: str | os.PathLike, backend: str = "local",
             jobs: int = 2, address: str | None = None, progress: bool = True,
             priority: Callable[[dict], float] | None = None) -> pd.DataFrame:
    """Run ``fn`` on every cell not already finished under ``out``; return all cells' rows in grid order.

    Parameters
    ----------
    fn : callable
        A top-level (picklable) function ``cell -> dict``.
    cells : list of dict
        The grid, e.g. from :func:`grid`.
    out : path
        Folder for ``cells/*.json`` and ``results.csv``.
    backend : {"local", "ray"}
        ``"local"``: a process pool of ``jobs`` workers (``jobs=1`` runs in this process). ``"ray"``: Ray
        tasks; ``address`` joins an existing cluster (e.g. ``"ray://head:10001"`` or ``"auto"``), otherwise
        a local Ray instance with ``jobs`` CPUs is started and shut down afterwards.
    priority : callable, optional
        ``cell -> number``: cells are started highest first (ties in grid order). Give the expected cost so
        the longest cells start first and no worker is left alone with a long one at the end of the sweep;
        the results keep grid order whatever it is.
    """
    check_choice("backend", backend, BACKENDS)
    check_int("jobs", jobs, minimum=1)
    cells = [dict(c) for c in cells]
    keys = [cell_key(c) for c in cells]
    if len(set(keys)) != len(keys):
        raise ConfigError("the grid repeats a cell; every cell's parameters must differ")
    folder = Path(out) / "cells"
    folder.mkdir(parents=True, exist_ok=True)
    todo = [(k, c) for k, c in zip(keys, cells, strict=True) if not (folder / f"{k}.json").exists()]
    if priority is not None:
        todo.sort(key=lambda item: -float(priority(item[1])))  # stable: ties keep grid order

    def save(key: str, row: dict) -> None:
        atomic_write_text(folder / f"{key}.json", json.dumps(row, default=str, indent=1))

    bar = tqdm(total=len(cells), initial=len(cells) - len(todo), desc="grid", unit="cell", disable=not progress)
    try:
        if todo and backend == "local":
            _run_local(fn, todo, jobs, save, bar)
        elif todo:
            _run_ray(fn, todo, jobs, address, save, bar)
    finally:
        bar.close()
    rows = [json.loads((folder / f"{k}.json").read_text()) for k in keys]
    frame = pd.DataFrame(rows)
    atomic_write_frame(frame, Path(out) / "results.csv", index=False)
    return frame


def _run_local(fn, todo, jobs, save, bar) -> None:
    if jobs == 1:
        for key, cell in todo:
            save(key, _run_one(fn, cell))
            bar.update()
        return
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        futures = {pool.submit(_run_one, fn, cell): key for key, cell in todo}
        for future in as_completed(futures):
            save(futures[future], future.result())
            bar.update()


def _run_ray(fn, todo, jobs, address, save, bar) -> None:
    try:
        import ray
    except ImportError as err:
        raise ConfigError("the ray backend needs Ray: pip install -e '.[ray]'") from err
    started = not ray.is_initialized()
    if started:
        if address:
            ray.init(address=address, log_to_driver=False)
        else:
            ray.init(num_cpus=jobs, include_dashboard=False, log_to_driver=False)
    try:
        task = ray.remote(_run_one)
        pending = {task.remote(fn, cell): key for key, cell in todo}
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            for ref in done:
                save(pending.pop(ref), ray.get(ref))
                bar.update()
    finally:
        if started:
            ray.shutdown()
