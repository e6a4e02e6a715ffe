"""The belief view: the whole network with every node's posterior and its credible interval, evidence and
do() by a click, in JupyterLab (:class:`~bnrl.views.widget.BeliefWidget`) and as a local web page
(``bnrl serve MODEL``, :mod:`bnrl.views.server`); both draw the answers of one
:class:`~bnrl.views.belief.BeliefState`.
"""

from bnrl._lazy import lazy_getattr

_LAZY = {**dict.fromkeys(("BeliefState", "layered_layout", "load_view_model"), "bnrl.views.belief"),
         **dict.fromkeys(("BeliefWidget", "view_screenshot"), "bnrl.views.widget"),
         **dict.fromkeys(("make_app", "serve"), "bnrl.views.server")}

__all__ = ["BeliefState", "BeliefWidget", "layered_layout", "load_view_model", "make_app", "serve", "view_screenshot"]

__getattr__ = lazy_getattr(__name__, _LAZY)
