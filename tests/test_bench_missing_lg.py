"""The continuous missing-cell benchmark's averaged ways (the default ``bnrl learn`` builds) run and score.

``--quick`` runs the fixed-DAG ways only (tests/test_benchmarks.py); this runs the structure-averaged ways on the
same tiny table: the average on the table with holes, on its complete-case rows and on the complete table,
beside EM on one DAG, each with a coverage and a width, and the complete-case rows fewer than the table's."""

from __future__ import annotations

import sys
from pathlib import Path

import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import bench_missing_lg  # noqa: E402


def test_the_averaged_ways_run_beside_em(tmp_path):
    out = tmp_path / "missing_lg.csv"
    bench_missing_lg.main(["--quick", "--ways", ",".join(bench_missing_lg.AVERAGED_WAYS), "--out", str(out)])
    done = pd.read_csv(out)
    assert set(done["way"]) == set(bench_missing_lg.AVERAGED_WAYS)
    scored = done.set_index("way")
    assert scored["coverage"].between(0, 1).all() and (scored["width"] > 0).all()
    assert scored.loc["complete_case_averaged", "rows"] < scored.loc["averaged", "rows"] == 300
    assert scored.loc["averaged", "missing_share"] > 0 == scored.loc["complete_averaged", "missing_share"]
    # a rerun finds the (seed, condition) done and adds nothing
    bench_missing_lg.main(["--quick", "--ways", ",".join(bench_missing_lg.AVERAGED_WAYS), "--out", str(out)])
    assert len(pd.read_csv(out)) == len(done)
