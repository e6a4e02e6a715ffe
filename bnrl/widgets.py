"""ipywidgets panels for interactive what-if queries: under the CPT posterior (notebook 04) and under a
linear-Gaussian network's posterior (notebook 08).

Pick a target, then for any other variable a state and whether it is *observed* (evidence) or *set*
(``do``); the panel answers P(target | evidence, do(...)) with its credible interval, as a plot and a table.
The logic lives here so tests can drive it by setting widget values, as a user would.
"""

from __future__ import annotations

import html

import ipywidgets as w
import matplotlib.pyplot as plt

from bnrl.errors import BnrlError
from bnrl.plots import plot_answer_draws, plot_interval_answer

ANY = "(any)"


def _show_error(panel, title: str, err: Exception) -> None:
    """Show a query's error in the panel (an impossible query is an answer to show, not a crash)."""
    panel.answer, panel.error = None, str(err)
    panel.summary.value = f"<b>{html.escape(title)}</b><br><span style='color:#b00'>{html.escape(panel.error)}</span>"
    panel.figure.clear_output()


def _draw(output, draw) -> None:
    """Replace what the Output widget shows with one small figure drawn by ``draw(ax)``."""
    output.clear_output(wait=True)
    with output:
        fig, ax = plt.subplots(figsize=(4, 2.6))
        draw(ax)
        plt.show()
    plt.close(fig)


class WhatIfPanel:
    """Dropdowns for target, evidence and interventions over a fitted :class:`~bnrl.models.cpt.CPTPosterior`.

    Attributes
    ----------
    target : ipywidgets.Dropdown
    states : dict of ipywidgets.Dropdown
        One per variable: ``"(any)"`` or a state.
    modes : dict of ipywidgets.ToggleButtons
        One per variable: ``"observe"`` (evidence) or ``"do"`` (intervention).
    summary : ipywidgets.HTML
        The answer as a table (or the error, for an impossible query); CSS class ``bnrl-summary``.
    answer : pandas.DataFrame or None
        The last answer (``posterior_query``'s frame); ``error`` holds the last error message.

    The posterior is a fitted :class:`~bnrl.models.cpt.CPTPosterior`, or the one a model file holds
    (:func:`bnrl.whatif.stored_posterior`, a :class:`~bnrl.models.posterior_file.DirichletNetwork`).
    """

    def __init__(self, posterior, target: str | None = None, variables=None, samples: int = 500,
                 level: float = 0.9, seed: int = 0, plot: bool = True) -> None:
        s = posterior.structure_
        if s is None:
            raise BnrlError("fit the CPTPosterior before building a panel (posterior.fit(data))")
        self.posterior, self.samples, self.level, self.seed, self.plot = posterior, samples, level, seed, plot
        nodes = [str(v) for v in s.nodes]
        variables = list(variables) if variables is not None else nodes
        self.target = w.Dropdown(options=nodes, value=target or nodes[-1], description="target")
        self.target.add_class("bnrl-target")
        self.states, self.modes, rows = {}, {}, []
        for v in variables:
            dd = w.Dropdown(options=[ANY, *map(str, s.states[v])], value=ANY, description=str(v),
                            layout=w.Layout(width="260px"))
            dd.add_class(f"bnrl-state-{v}")
            mode = w.ToggleButtons(options=["observe", "do"], value="observe", style={"button_width": "80px"})
            mode.add_class(f"bnrl-mode-{v}")
            self.states[v], self.modes[v] = dd, mode
            rows.append(w.HBox([dd, mode]))
        self.summary = w.HTML()
        self.summary.add_class("bnrl-summary")
        self.figure = w.Output()
        self.answer, self.error = None, ""
        for widget in [self.target, *self.states.values(), *self.modes.values()]:
            widget.observe(self._changed, names="value")
        self.widget = w.HBox([w.VBox([self.target, *rows]), w.VBox([self.summary, self.figure])])
        self.update()

    def assignment(self) -> tuple[dict, dict]:
        """The current (evidence, interventions), skipping the target and variables left at "(any)"."""
        evidence, do = {}, {}
        for v, dd in self.states.items():
            if dd.value == ANY or v == self.target.value:
                continue
            state = self._state(v, dd.value)
            (do if self.modes[v].value == "do" else evidence)[v] = state
        return evidence, do

    def _state(self, var, label):
        return next(st for st in self.posterior.structure_.states[var] if str(st) == label)

    def _changed(self, _change) -> None:
        self.update()

    def update(self) -> None:
        """Recompute the answer for the current widget values and redraw the table and the plot."""
        evidence, do = self.assignment()
        cond = ", ".join([f"{k}={v}" for k, v in evidence.items()] + [f"do({k}={v})" for k, v in do.items()])
        title = f"P({self.target.value}{' | ' + cond if cond else ''})"
        try:
            self.answer = self.posterior.query(self.target.value, evidence=evidence, do=do, samples=self.samples,
                                               level=self.level, seed=self.seed)
            self.error = ""
        except BnrlError as err:
            _show_error(self, title, err)
            return
        rows = "".join(
            f"<tr><td>{html.escape(str(k))}</td><td>{r['mean']:.3f}</td><td>[{r['lower']:.3f}, {r['upper']:.3f}]</td></tr>"
            for k, r in self.answer.iterrows()
        )
        self.summary.value = (f"<b>{html.escape(title)}</b><table><tr><th>state</th><th>mean</th>"
                              f"<th>{self.level:.0%} interval</th></tr>{rows}</table>")
        if self.plot:
            _draw(self.figure, lambda ax: plot_interval_answer(self.answer, ax=ax, title=title))


class GaussianWhatIfPanel:
    """The what-if panel for a fitted linear-Gaussian network (:class:`~bnrl.models.lgbn.LinearGaussianPosterior`).

    Continuous variables take a number, not a state: each variable has a checkbox (use it or not), a value and
    the observe / do toggle; the target may carry a threshold, which turns the answer from ``E[target | ...]``
    into ``P(target > threshold | ...)``. The answer is the posterior's ``query`` (point, mean, sd and the
    credible interval) with a histogram of the answer over posterior draws.

    Attributes: ``target`` (Dropdown), ``use`` / ``values`` / ``modes`` (one Checkbox, FloatText and
    ToggleButtons per variable), ``threshold`` (Checkbox) with ``threshold_value`` (FloatText), ``summary``
    (HTML, CSS class ``bnrl-summary``), ``answer`` (the last ``query`` dict or ``None``) and ``error``.
    """

    def __init__(self, posterior, target: str | None = None, variables=None, samples: int = 500,
                 level: float = 0.9, seed: int = 0, plot: bool = True) -> None:
        nodes = getattr(posterior, "nodes_", None)
        if not nodes:
            raise BnrlError("fit the LinearGaussianPosterior before building a panel (posterior.fit(dag, data))")
        self.posterior, self.samples, self.level, self.seed, self.plot = posterior, samples, level, seed, plot
        names = [str(v) for v in nodes]
        self._node = dict(zip(names, nodes, strict=True))
        variables = [str(v) for v in variables] if variables is not None else names
        self.target = w.Dropdown(options=names, value=str(target) if target is not None else names[-1],
                                 description="target")
        self.threshold = w.Checkbox(value=False, description="P(target > t)")
        self.threshold_value = w.FloatText(value=0.0, description="t", layout=w.Layout(width="160px"))
        self.use, self.values, self.modes, rows = {}, {}, {}, []
        for v in variables:
            self.use[v] = w.Checkbox(value=False, description=v, layout=w.Layout(width="120px"))
            self.values[v] = w.FloatText(value=0.0, layout=w.Layout(width="90px"))
            self.modes[v] = w.ToggleButtons(options=["observe", "do"], value="observe",
                                            style={"button_width": "70px"})
            rows.append(w.HBox([self.use[v], self.values[v], self.modes[v]]))
        self.summary = w.HTML()
        self.summary.add_class("bnrl-summary")
        self.figure = w.Output()
        self.answer, self.error = None, ""
        for widget in [self.target, self.threshold, self.threshold_value, *self.use.values(),
                       *self.values.values(), *self.modes.values()]:
            widget.observe(lambda _change: self.update(), names="value")
        self.widget = w.HBox([w.VBox([self.target, w.HBox([self.threshold, self.threshold_value]), *rows]),
                              w.VBox([self.summary, self.figure])])
        self.update()

    def assignment(self) -> tuple[dict, dict]:
        """The current (evidence, interventions): the ticked variables other than the target."""
        evidence, do = {}, {}
        for v, box in self.use.items():
            if box.value and v != self.target.value:
                (do if self.modes[v].value == "do" else evidence)[self._node[v]] = float(self.values[v].value)
        return evidence, do

    def update(self) -> None:
        """Recompute the answer for the current widget values and redraw the table and the histogram."""
        evidence, do = self.assignment()
        threshold = float(self.threshold_value.value) if self.threshold.value else None
        cond = ", ".join([f"{k}={v:g}" for k, v in evidence.items()] + [f"do({k}={v:g})" for k, v in do.items()])
        what = f"P({self.target.value} > {threshold:g}" if threshold is not None else f"E[{self.target.value}"
        title = f"{what}{' | ' + cond if cond else ''}{')' if threshold is not None else ']'}"
        target = self._node[self.target.value]
        try:
            self.answer = self.posterior.query(target, evidence=evidence, do=do, threshold=threshold,
                                               samples=self.samples, level=self.level, seed=self.seed)
            self.error = ""
        except BnrlError as err:
            _show_error(self, title, err)
            return
        a = self.answer
        self.summary.value = (f"<b>{html.escape(title)}</b><table><tr><th>point</th><th>mean</th><th>sd</th>"
                              f"<th>{self.level:.0%} interval</th></tr><tr><td>{a['point']:.3f}</td>"
                              f"<td>{a['mean']:.3f}</td><td>{a['sd']:.3f}</td>"
                              f"<td>[{a['lower']:.3f}, {a['upper']:.3f}]</td></tr></table>")
        if self.plot:
            draws = self.posterior.answer_draws(target, evidence=evidence, do=do, threshold=threshold,
                                                samples=self.samples, seed=self.seed)
            _draw(self.figure, lambda ax: plot_answer_draws(draws.numpy(), a, ax=ax, title=title))
