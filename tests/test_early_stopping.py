"""RLSS early stopping (``patience``), the DP's optimality certificate (``certify``), the 30-second defaults, and
the bench_rlss smoke run."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from bnrl.data import make_benchmark
from bnrl.errors import ConfigError
from bnrl.scores.linear import BICScore
from bnrl.structure.exact import exact_search
from bnrl.structure.learn import learn
from bnrl.structure.rlss import RLSS, RLSS_P, RLSSConfig

SMALL = {"batch_size": 16, "input_batches": 2, "input_rows": 16, "hidden_dim": 16, "n_layers": 1,
         "progress": False}


@pytest.fixture(scope="module")
def data():
    return make_benchmark(d=5, n=1000, edge_prob=0.5, noise="gaussian", seed=2).data


def test_patience_must_be_positive(data):
    for bad in (0, -3, 2.5, True):
        with pytest.raises(ConfigError, match="patience"):
            RLSSConfig(patience=bad).validate()
    with pytest.raises(ConfigError, match="patience"):
        RLSS_P(patience=0)
    with pytest.raises(ConfigError, match="patience"):
        learn("rlss_p", data, patience=-1)
    with pytest.raises(ConfigError, match="certify"):
        RLSSConfig(certify="yes").validate()


def test_patience_stops_where_the_best_dag_stalls(data):
    model = RLSS(n_iterations=3000, patience=15, **SMALL).fit(data)
    assert model.stopped_early_ and model.stop_reason_ == "patience"
    assert model.n_iter_ < 3000
    # the same search run for exactly that many iterations without early stopping: same path, same result
    full = RLSS(n_iterations=model.n_iter_, patience=None, **SMALL).fit(data)
    assert full.stop_reason_ == "n_iterations" and not full.stopped_early_
    assert full.score_ == model.score_
    # and its best DAG last improved exactly `patience` iterations before the end
    longer = RLSS(n_iterations=model.n_iter_ - 15, patience=None, **SMALL).fit(data)
    assert longer.score_ == model.score_


def test_patience_survives_a_resume(tmp_path, data):
    ref = RLSS(n_iterations=3000, patience=15, checkpoint_every=5, **SMALL).fit(data)
    ckpt = tmp_path / "run.pt"
    RLSS(n_iterations=10, patience=None, checkpoint_every=5, **SMALL).fit(data, checkpoint=ckpt)
    resumed = RLSS(n_iterations=3000, patience=15, checkpoint_every=5, **SMALL).fit(data, checkpoint=ckpt)
    assert (resumed.n_iter_, resumed.score_) == (ref.n_iter_, ref.score_)
    again = RLSS(n_iterations=3000, patience=15, checkpoint_every=5, **SMALL).fit(data, checkpoint=ckpt)
    assert again.n_iter_ == ref.n_iter_ and again.stop_reason_ == "patience"


def test_certificate(data):
    model = RLSS_P(n_iterations=30, **SMALL).fit(data)
    cert = model.certificate_
    opt = exact_search(BICScore(data)).score
    assert cert["status"] == "ok" and cert["optimum"] == pytest.approx(opt)
    assert cert["optimal"] == (abs(model.score_ - opt) <= 1e-6 * abs(opt)) and cert["gap"] >= -1e-6
    assert RLSS_P(n_iterations=5, certify=False, **SMALL).fit(data).certificate_ is None
    assert RLSS_P(n_iterations=5, certify_max_d=4, **SMALL).fit(data).certificate_ is None
    forced = RLSS(n_iterations=5, certify=True, certify_max_d=2, **SMALL).fit(data).certificate_
    assert forced["status"] == "ok" and forced["gap"] >= -1e-6
    res = learn("rlss_p", data, n_iterations=30, **{k: v for k, v in SMALL.items() if k != "progress"})
    assert res.params["certificate"]["optimal"] is not None and res.params["stop_reason"] in (
        "patience", "n_iterations")


def test_defaults_are_the_30_second_setting():
    cfg = RLSSConfig()
    assert (cfg.n_iterations, cfg.patience, cfg.certify) == (3000, 500, "auto")


def test_bench_rlss_quick(tmp_path):
    root = Path(__file__).resolve().parents[1]
    out = subprocess.run([sys.executable, str(root / "benchmarks" / "bench_rlss.py"), "--quick", "--out",
                          str(tmp_path / "rlss.csv")], capture_output=True, text=True, timeout=240, cwd=root)
    assert out.returncode == 0, out.stderr[-2000:]
    import pandas as pd

    frame = pd.read_csv(tmp_path / "rlss_defaults.csv")
    assert {"run", "seconds", "cpu_seconds", "optimal", "n_iter", "stop_reason"} <= set(frame.columns)
    assert set(frame["run"]) == {"default", "paper_20k"}


def test_cli_patience_and_certificate(tmp_path, data):
    from typer.testing import CliRunner

    from bnrl.cli import app

    path = tmp_path / "x.csv"
    data.to_csv(path, index=False)
    runner = CliRunner()
    base = ["learn", str(path), "--method", "rlss_p", "--iterations", "20", "--no-progress"]
    for bad in ("0", "-2", "soon"):
        res = runner.invoke(app, [*base, "--patience", bad])
        # (bnrl.cli.main turns the ConfigError into one "error: ..." line and exit status 2)
        assert isinstance(res.exception, ConfigError) and "patience" in str(res.exception)
    res = runner.invoke(app, [*base, "--patience", "off", "--json"])
    assert res.exit_code == 0, res.output
    import json

    report = json.loads(res.output)
    assert report["iterations"] == 20 and report["stop_reason"] == "n_iterations"
    assert report["certificate"].startswith("optimal=")


def test_bench_structure_patience_is_checked(tmp_path):
    from bnrl.experiments.structure import run_structure_benchmark

    with pytest.raises(ConfigError, match="patience"):
        run_structure_benchmark(tmp_path, ["obs"], noises=["gaussian"], seeds=[0], patience=0)
