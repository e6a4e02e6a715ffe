"""MCMC diagnostics that warn: R-hat, ESS and divergences of every NUTS fit, past the Vehtari et al. thresholds."""

import warnings

import networkx as nx
import numpy as np
import pandas as pd
import pytest

from bnrl.models.cpt import CPTPosterior
from bnrl.models.diagnostics import ConvergenceWarning, fit_diagnostics, warn_unconverged


def _iid(chains=2, n=500, seed=0):
    rng = np.random.default_rng(seed)
    return {"mu": rng.standard_normal(chains * n), "beta": rng.standard_normal((chains * n, 2))}


def test_well_mixed_draws_pass_without_a_warning():
    diag = fit_diagnostics(_iid(), chains=2)
    assert list(diag["parameter"]) == ["mu", "beta[0]", "beta[1]"]
    assert (diag["rhat"] < 1.01).all() and (diag["ess_bulk"] > 200).all() and (diag["ess_tail"] > 200).all()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert warn_unconverged(diag, "iid") is False


def test_drifting_stuck_and_divergent_fits_warn_with_their_numbers():
    rng = np.random.default_rng(1)
    drifting = {"x": np.concatenate([rng.normal(0, 1, 300), rng.normal(3, 1, 300)])}  # two chains apart
    with pytest.warns(ConvergenceWarning, match=r"drift: NUTS has not converged: split R-hat [0-9.]+ > 1.01 \(x\)"):
        assert warn_unconverged(fit_diagnostics(drifting, chains=2), "drift")
    stuck = fit_diagnostics({"s": np.ones(40)})
    assert stuck["rhat"].iloc[0] == np.inf and stuck["ess_bulk"].iloc[0] == 0
    with pytest.warns(ConvergenceWarning, match="ESS bulk 0"):
        warn_unconverged(stuck, "stuck")
    with pytest.warns(ConvergenceWarning, match="3 divergent transition"):
        warn_unconverged(fit_diagnostics(_iid(), divergences=3, chains=2), "div")
    short = fit_diagnostics(_iid(chains=1, n=60))  # one chain, split in halves; 60 draws < 100 effective
    with pytest.warns(ConvergenceWarning, match=r"< 100 \(1 chain\(s\) x 100\)"):
        warn_unconverged(short, "short")


def test_cpt_nuts_fit_records_its_diagnostics_and_warns_when_short():
    rng = np.random.default_rng(0)
    a = rng.random(300) < 0.4
    df = pd.DataFrame({"a": np.where(a, "y", "n"), "b": np.where(rng.random(300) < np.where(a, 0.8, 0.3), "y", "n")})
    with pytest.warns(ConvergenceWarning, match=r"CPTPosterior.fit\(method='nuts'\)"):
        post = CPTPosterior(nx.DiGraph([("a", "b")]), prior="k2").fit(df, method="nuts", num_samples=30,
                                                                     num_warmup=30, show_progress=False)
    diag = post.diagnostics_
    assert list(diag.columns) == ["parameter", "rhat", "ess_bulk", "ess_tail", "divergences", "chains", "draws"]
    assert len(diag) == 2 + 4  # theta_a (1 x 2) and theta_b (2 x 2), one row per scalar
    assert (diag["draws"] == 30).all()
    assert CPTPosterior(nx.DiGraph([("a", "b")])).fit(df, method="conjugate").diagnostics_ is None


def test_bayesrl_psrl_hier_writes_every_fit_s_diagnostics(tmp_path):
    from bnrl.cli import run_cli

    code, _, stderr = run_cli("bayesrl", "--env", "riverswim", "--agent", "psrl_hier", "--episodes", "8",
                              "--seed", "0", "--out", str(tmp_path), "--no-progress")
    assert code == 0, stderr
    diag = pd.read_csv(tmp_path / "diagnostics.csv")
    assert list(diag.columns[:5]) == ["episode", "transitions", "parameter", "rhat", "ess_bulk"]
    assert "divergences" in diag.columns and len(diag) > 0
    assert diag["episode"].between(1, 8).all() and diag["parameter"].str.startswith(("kappa", "phi")).all()
    assert "warning:" in stderr and "has not converged" in stderr  # the CLI prints the warning as one line
    code, _, _ = run_cli("bayesrl", "--env", "riverswim", "--agent", "psrl", "--episodes", "3", "--out",
                         str(tmp_path / "indep"), "--no-progress")
    assert code == 0 and not (tmp_path / "indep" / "diagnostics.csv").exists()  # no MCMC, no diagnostics
