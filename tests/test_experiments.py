"""Experiment grids: resumable, atomic, and the same results on the local pool and on a local Ray instance."""

import json

import pandas as pd
import pytest

from bnrl.errors import ConfigError
from bnrl.experiments import cell_key, grid, run_grid
from bnrl.experiments.structure import structure_cell


def exact_cell(cell):
    """A real, seeded experiment cell from the library: the structure benchmark's, on a small dataset."""
    return structure_cell({**cell, "d": 5, "n": 300})


def flaky_cell(cell):
    if cell["seed"] == 1:
        raise RuntimeError("boom")
    return {"value": cell["seed"] * 10}


CELLS = grid(seed=[0, 1], noise=["gaussian", "nongaussian"], method=["exact", "k2"])


def test_grid_and_keys():
    assert len(CELLS) == 8 and CELLS[1] == {"seed": 0, "noise": "gaussian", "method": "k2"}
    assert cell_key({"a": 1, "b": 2}) == cell_key({"b": 2, "a": 1}) != cell_key({"a": 2, "b": 1})


def test_local_pool_equals_serial_and_ray(tmp_path):
    cells = [{**c, "d": 5, "n": 300} for c in CELLS]
    serial = run_grid(structure_cell, cells, tmp_path / "serial", jobs=1, progress=False)
    pool = run_grid(structure_cell, cells, tmp_path / "pool", jobs=2, progress=False)
    ray_frame = run_grid(structure_cell, cells, tmp_path / "ray", backend="ray", jobs=2, progress=False)
    assert {"shd", "tpr", "fdr", "bic_gap", "seconds"} <= set(serial.columns)
    exact = serial[serial.method == "exact"]
    assert (exact.bic_gap.abs() < 1e-6).all()  # the oracle is the optimum
    assert (serial[serial.method == "k2"].bic_gap > -1e-6).all()  # nothing beats it
    timing = ["seconds"]
    pd.testing.assert_frame_equal(serial.drop(columns=timing), pool.drop(columns=timing))
    pd.testing.assert_frame_equal(serial.drop(columns=timing), ray_frame.drop(columns=timing))
    assert (tmp_path / "ray" / "results.csv").exists()


def test_rerun_skips_finished_cells_and_failure_keeps_done_ones(tmp_path):
    with pytest.raises(RuntimeError, match="boom"):
        run_grid(flaky_cell, grid(seed=[0, 1, 2]), tmp_path, jobs=1, progress=False)
    done = sorted(p.name for p in (tmp_path / "cells").glob("*.json"))
    assert done == [f"{cell_key({'seed': 0})}.json"]  # seed 0 finished before seed 1 failed
    # mark the finished cell so a re-run that recomputed it would be caught
    path = tmp_path / "cells" / done[0]
    row = json.loads(path.read_text())
    path.write_text(json.dumps({**row, "value": -1}))
    frame = run_grid(flaky_cell, grid(seed=[0, 2]), tmp_path, jobs=1, progress=False)
    assert frame["value"].tolist() == [-1, 20]
    assert not list((tmp_path / "cells").glob(".*.tmp"))


@pytest.mark.parametrize(
    "kwargs, match",
    [(dict(backend="spark"), "backend='spark' is not supported; use one of 'local', 'ray'"), (dict(jobs=0), "jobs=0 must be an integer >= 1")],
)
def test_bad_options(tmp_path, kwargs, match):
    with pytest.raises(ConfigError, match=match):
        run_grid(exact_cell, CELLS, tmp_path, progress=False, **kwargs)


def test_repeated_cell_and_bad_result(tmp_path):
    with pytest.raises(ConfigError, match="repeats a cell"):
        run_grid(exact_cell, [{"seed": 0}, {"seed": 0}], tmp_path, progress=False)
    with pytest.raises(ConfigError, match="repeat cell parameters"):
        run_grid(_echo, [{"seed": 0}], tmp_path, jobs=1, progress=False)


def _echo(cell):
    return {"seed": 1}


def test_orient_cell_reports_both_readings():
    from bnrl.experiments.structure import orient_cell

    row = orient_cell({"method": "exact", "noise": "nongaussian", "seed": 0})
    assert set(row) == {"shd_before", "shd_guarded", "shd_paper", "note"}
    assert row["shd_guarded"] <= row["shd_before"]  # measured 2 -> 0 on this seed


def test_structure_benchmark_shares_one_search_per_score(tmp_path):
    from bnrl.experiments.structure import run_structure_benchmark, summarize_structure

    frame = run_structure_benchmark(tmp_path, ["rlss", "rlss_p", "exact"], noises=["gaussian"], seeds=[0],
                                    iterations=30, scores=["bic", "bic_equal"], jobs=1, progress=False,
                                    d=5, n=300)
    assert len(frame) == 5  # two scores for each RL method, one exact
    searches = sorted(p.name for p in (tmp_path / "searches").iterdir())
    assert len(searches) == 2 and all(p.endswith(".pt") for p in searches)
    rl = frame[frame.method != "exact"].set_index(["method", "score"])
    assert set(rl["search_score"]) == {"bic", "bic_equal"}
    # RLSS_P resumed RLSS's finished search, so its time includes that search's time
    for s in ("bic", "bic_equal"):
        assert rl.loc[("rlss_p", s), "seconds"] >= rl.loc[("rlss", s), "seconds"] * 0.99
    labels = set(summarize_structure(frame).index.get_level_values("method"))
    assert labels == {"rlss[bic]", "rlss[bic_equal]", "rlss_p[bic]", "rlss_p[bic_equal]", "exact"}
    with pytest.raises(ConfigError, match="scores"):
        run_structure_benchmark(tmp_path / "bad", ["rlss"], scores=["aic"], progress=False)


_STARTED: list[int] = []


def _record_cell(cell):
    _STARTED.append(cell["seed"])
    return {"value": cell["seed"]}


def test_priority_starts_the_costliest_cells_first_and_keeps_grid_order(tmp_path):
    _STARTED.clear()
    cells = grid(seed=[0, 1, 2, 3])
    frame = run_grid(_record_cell, cells, tmp_path, jobs=1, progress=False, priority=lambda c: c["seed"] % 3)
    assert _STARTED == [2, 1, 0, 3]  # highest first, ties in grid order
    assert frame["seed"].tolist() == [0, 1, 2, 3] and frame["value"].tolist() == [0, 1, 2, 3]
