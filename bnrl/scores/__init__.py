"""Structure scores: how good a DAG is for a table, as a cost (LOWER IS BETTER), decomposable and cached.

* :mod:`bnrl.scores.linear` -- BIC (eqs. 10-11) and GRSS of linear-Gaussian SEMs;
* :mod:`bnrl.scores.discrete` -- BIC (eq. 10 with categorical CPTs) and BDeu of discrete tables;
* :mod:`bnrl.scores.nongaussian` -- eq. 11 plus the LiNGAM likelihood's non-Gaussian term;
* :mod:`bnrl.scores.additive` -- ridge B-spline regressions per node (eq. 10 beyond linear);
* :mod:`bnrl.scores.registry` -- :func:`~bnrl.scores.registry.make_score`, the one place a score's name
  becomes a score object, and what each class declares it supports.

The package imports nothing itself, so ``import bnrl.scores.linear`` does not load the others.
"""
