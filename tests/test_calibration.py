"""Simulation-based calibration: every closed-form posterior passes, and a broken update is caught."""

import numpy as np
import pandas as pd
import pytest
import torch

from bnrl.errors import ConfigError
from bnrl.models.calibration import (
    SBC_CASES,
    SBCCase,
    nig_case,
    plot_ecdf_difference,
    river_importance_case,
    sbc_ranks,
    sbc_test,
)

REPS = 40  # a few dozen replications: seconds per model, and still power against the breaks below


# The exact posteriors: each must pass. The approximate one (SVI with missing cells, seconds per replication)
# is measured by `bnrl bench calibration`, where it is reported whether it passes or not.
EXACT = sorted(name for name, make in SBC_CASES.items() if make().method == "exact")


def test_every_library_posterior_has_a_case():
    assert {"cpt_conjugate", "cpt_svi_missing", "cpt_nuts", "nig_regression", "linear_q", "linear_dynamics",
            "tabular_dynamics", "river_psrl_refit", "river_psrl_importance"} <= set(SBC_CASES)
    assert {make().method for make in SBC_CASES.values()} == {"exact", "SVI", "MCMC", "IS"}


def test_the_river_prior_is_ranked_as_psrl_draws_it():
    ranks = sbc_ranks(SBC_CASES["river_psrl_refit"](), 3, draws=10, seed=0)  # the refit keeps 10 draws
    assert set(ranks["parameter"]) == {f"phi[{a},{k}]" for a in range(2) for k in range(3)} | {"kappa[0]", "kappa[1]"}
    assert ranks["rank"].between(0, 10).all() and (ranks["method"] == "MCMC").all()


@pytest.fixture(scope="module", params=EXACT)
def ranks(request):
    return sbc_ranks(SBC_CASES[request.param](), REPS, draws=99, seed=0)


def test_ranks_frame(ranks):
    assert list(ranks.columns) == ["model", "method", "replication", "parameter", "rank", "draws"]
    assert ranks["rank"].between(0, 99).all()
    assert ranks.groupby("parameter").size().eq(REPS).all()


def test_every_closed_form_posterior_passes_its_sbc(ranks):
    result = sbc_test(ranks)
    assert result["replications"].eq(REPS).all()
    assert result["passed"].all(), result.to_string()


def _twice(prior, X, y):
    """A broken update that counts every observation twice: an over-confident posterior."""
    return prior.update(torch.cat([X, X]), torch.cat([y, y]))


def _too_wide(prior, X, y):
    """A broken update whose weights are drawn with four times the posterior's variance."""
    post = prior.update(X, y)
    return type(post)(post.mean, post.precision / 4.0, post.a, post.b)


@pytest.mark.parametrize("broken", [_twice, _too_wide], ids=["data_counted_twice", "variance_x4"])
def test_a_broken_update_fails(broken):
    result = sbc_test(sbc_ranks(nig_case(update=broken), REPS, draws=99, seed=0))
    assert not result["passed"].all()
    # far below the Bonferroni threshold: not a near miss that rounding could turn into a pass
    assert result["pvalue"].min() < result["threshold"].iloc[0] / 10


# The river prior as psrl_hier_is draws it (a fresh importance-sampling fit on all data): it must pass, and
# a broken update of its counts must fail.
def test_the_river_prior_by_importance_sampling_passes_its_sbc():
    result = sbc_test(sbc_ranks(SBC_CASES["river_psrl_importance"](), REPS, draws=99, seed=0))
    assert len(result) == 8 and (result["method"] == "IS").all()
    assert result["passed"].all(), result.to_string()


def _four_times(m):
    """A broken update that counts every move four times: an over-confident posterior."""
    return 4.0 * m


def _states_pooled(m):
    """A broken update that gives every interior state the pooled average counts (how alike the states are,
    kappa's information, is lost)."""
    return np.repeat(m.mean(0, keepdims=True), m.shape[0], axis=0)


@pytest.mark.parametrize("broken", [_four_times, _states_pooled], ids=["counts_x4", "states_pooled"])
def test_a_broken_river_update_fails_the_sbc(broken):
    result = sbc_test(sbc_ranks(river_importance_case(moves=broken), REPS, draws=99, seed=0))
    assert not result["passed"].all()
    assert result["pvalue"].min() < result["threshold"].iloc[0] / 10  # far below: no near miss


def test_same_seed_same_ranks_and_resume_by_replication():
    case = nig_case()
    a = sbc_ranks(case, 6, draws=19, seed=3)
    pd.testing.assert_frame_equal(a, sbc_ranks(case, 6, draws=19, seed=3))
    first = sbc_ranks(case, 4, draws=19, seed=3)  # the first replications of a longer run are the same
    pd.testing.assert_frame_equal(first, a[a["replication"] < 4].reset_index(drop=True))
    assert not a.equals(sbc_ranks(case, 6, draws=19, seed=4))


def test_uniform_ranks_pass_and_piled_ranks_fail():
    rng = np.random.default_rng(0)
    n = 200
    uniform = pd.DataFrame({"model": "m", "method": "exact", "replication": range(n), "parameter": "x",
                            "rank": rng.integers(0, 100, n), "draws": 99})
    assert sbc_test(uniform)["passed"].all()
    piled = uniform.assign(rank=np.where(rng.random(n) < 0.5, 0, 99))  # an over-confident posterior's U shape
    assert not sbc_test(piled)["passed"].any()


def test_ecdf_difference_plot(ranks):
    ax = plot_ecdf_difference(ranks)
    assert len(ax.lines) >= ranks["parameter"].nunique()
    with pytest.raises(ConfigError, match="no ranks for model"):
        plot_ecdf_difference(ranks, model="nope")


def test_bad_cases_and_arguments():
    with pytest.raises(ConfigError, match="method"):
        SBCCase("x", "guess", lambda s: ({}, None), lambda d, n, s: {})
    bad_shape = SBCCase("x", "exact", lambda s: ({"a": np.zeros(2)}, None), lambda d, n, s: {"a": np.zeros(n)})
    with pytest.raises(ConfigError, match="shape"):
        sbc_ranks(bad_shape, 2, draws=5)
    missing = SBCCase("x", "exact", lambda s: ({"a": 0.0}, None), lambda d, n, s: {})
    with pytest.raises(ConfigError, match="no draws of 'a'"):
        sbc_ranks(missing, 2, draws=5)
    with pytest.raises(ConfigError, match="replications"):
        sbc_ranks(nig_case(), 0)
    with pytest.raises(ConfigError, match="alpha"):
        sbc_test(pd.DataFrame(columns=["model", "method", "parameter", "rank", "draws"]), alpha=2)


def test_bench_calibration_command_writes_sbc_and_resumes(tmp_path):
    from bnrl.cli import run_cli

    out = tmp_path / "sbc"
    args = ["bench", "calibration", "--out", str(out), "--models", "nig_regression,linear_q",
            "--replications", "12", "--draws", "19"]
    code, stdout, stderr = run_cli(*args)
    assert code == 0, stderr
    sbc = pd.read_csv(out / "sbc.csv")
    assert list(sbc.columns[:5]) == ["model", "parameter", "replications", "pvalue", "method"]
    assert set(sbc["model"]) == {"nig_regression", "linear_q"} and sbc["replications"].eq(12).all()
    assert (out / "sbc_linear_q.png").stat().st_size > 0
    first = pd.read_csv(out / "ranks.csv")
    (out / "cells" / sorted(p.name for p in (out / "cells").iterdir())[0]).unlink()  # a killed run's state
    assert run_cli(*args)[0] == 0
    pd.testing.assert_frame_equal(first, pd.read_csv(out / "ranks.csv"))
    code, _, stderr = run_cli("bench", "calibration", "--out", str(out), "--models", "nope")
    assert code == 2 and "error:" in stderr and "nig_regression" in stderr
