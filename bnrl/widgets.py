"""An ipywidgets panel for interactive what-if queries under the CPT posterior (notebook 04).

Pick a target, then for any other variable a state and whether it is *observed* (evidence) or *set*
(``do``); the panel answers P(target | evidence, do(...)) with its credible interval, as a plot and a table.
The logic lives here so tests can drive it by setting widget values, as a user would.
"""

from __future__ import annotations

import html

import ipywidgets as w
import matplotlib.pyplot as plt

from bnrl.errors import BnrlError
from bnrl.inference.posterior import posterior_query
from bnrl.plots import plot_interval_answer

ANY = "(any)"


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
            self.answer = posterior_query(self.posterior, self.target.value, evidence=evidence, do=do,
                                          samples=self.samples, level=self.level, seed=self.seed)
            self.error = ""
        except BnrlError as err:
            self.answer, self.error = None, str(err)
            self.summary.value = f"<b>{html.escape(title)}</b><br><span style='color:#b00'>{html.escape(self.error)}</span>"
            self.figure.clear_output()
            return
        rows = "".join(
            f"<tr><td>{html.escape(str(k))}</td><td>{r['mean']:.3f}</td><td>[{r['lower']:.3f}, {r['upper']:.3f}]</td></tr>"
            for k, r in self.answer.iterrows()
        )
        self.summary.value = (f"<b>{html.escape(title)}</b><table><tr><th>state</th><th>mean</th>"
                              f"<th>{self.level:.0%} interval</th></tr>{rows}</table>")
        if self.plot:
            self.figure.clear_output(wait=True)
            with self.figure:
                fig, ax = plt.subplots(figsize=(4, 2.6))
                plot_interval_answer(self.answer, ax=ax, title=title)
                plt.show()
            plt.close(fig)
