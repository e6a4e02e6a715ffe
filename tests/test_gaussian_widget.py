"""The continuous what-if panel, driven by setting widget values as a user would."""

import networkx as nx
import numpy as np
import pandas as pd
import pytest

from bnrl.errors import BnrlError
from bnrl.models.lgbn import LinearGaussianPosterior
from bnrl.widgets import GaussianWhatIfPanel


@pytest.fixture(scope="module")
def post():
    rng = np.random.default_rng(0)
    a = rng.normal(size=800)
    b = 2.0 * a + rng.normal(size=800)
    c = -1.0 * b + rng.normal(size=800)
    dag = nx.DiGraph([("a", "b"), ("b", "c")])
    return LinearGaussianPosterior().fit(dag, pd.DataFrame({"a": a, "b": b, "c": c}))


def test_do_and_observe_give_the_posteriors_answers(post):
    panel = GaussianWhatIfPanel(post, target="a", samples=200, plot=False)
    assert panel.assignment() == ({}, {})
    assert panel.answer == post.query("a", samples=200)
    panel.use["c"].value = True
    panel.values["c"].value = 4.0  # observing c = 4 says a is well below 0 (c = -2a + noise)
    assert panel.assignment() == ({"c": 4.0}, {})
    assert panel.answer == post.query("a", evidence={"c": 4.0}, samples=200)
    assert panel.answer["point"] < -1.0
    panel.modes["c"].value = "do"  # setting c says nothing about its cause
    assert panel.assignment() == ({}, {"c": 4.0})
    assert abs(panel.answer["point"]) < 0.2
    assert "do(c=4)" in panel.summary.value


def test_threshold_turns_the_answer_into_a_probability(post):
    panel = GaussianWhatIfPanel(post, target="c", samples=200, plot=False)
    panel.use["a"].value, panel.modes["a"].value, panel.values["a"].value = True, "do", 1.0
    panel.threshold.value = True
    expected = post.query("c", do={"a": 1.0}, threshold=0.0, samples=200)
    assert panel.answer == expected and 0.0 <= expected["lower"] <= expected["upper"] <= 1.0
    assert "P(c &gt; 0 | do(a=1))" in panel.summary.value


def test_target_is_never_its_own_evidence_and_errors_show_in_the_panel(post):
    panel = GaussianWhatIfPanel(post, target="b", samples=100, plot=False)
    panel.use["b"].value = True
    assert panel.assignment() == ({}, {})
    panel.samples = 0
    panel.update()
    assert panel.answer is None and "samples" in panel.error
    assert "color:#b00" in panel.summary.value


def test_plot_draws_the_answers_histogram_only_when_asked(post, monkeypatch):
    import matplotlib

    import bnrl.widgets

    matplotlib.use("Agg")
    drawn = []
    real = bnrl.widgets.plot_answer_draws
    monkeypatch.setattr(bnrl.widgets, "plot_answer_draws",
                        lambda draws, answer, **kw: drawn.append((len(draws), answer, kw["title"])) or real(
                            draws, answer, **kw))
    GaussianWhatIfPanel(post, target="c", samples=100, plot=False)
    assert drawn == []
    panel = GaussianWhatIfPanel(post, target="c", samples=100, plot=True)
    assert drawn == [(100, panel.answer, "E[c]")]
    panel.use["a"].value = True
    assert drawn[-1][2] == "E[c | a=0]" and len(drawn) == 2


def test_an_unfitted_posterior_is_refused():
    with pytest.raises(BnrlError, match="fit the LinearGaussianPosterior"):
        GaussianWhatIfPanel(LinearGaussianPosterior())
