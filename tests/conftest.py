import os
from pathlib import Path

import matplotlib
import pytest

matplotlib.use("Agg")
os.environ.setdefault("BNRL_QUICK", "1")

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def root() -> Path:
    return ROOT


@pytest.fixture(scope="module")
def weak_edge():
    """a -> b -> c with a true but weak a -> c (0.2 < 0.3): the 0.3 cut drops it, the BIC wants it back."""
    import numpy as np
    import pandas as pd

    rng = np.random.default_rng(0)
    n = 5000
    a = rng.normal(size=n)
    b = 1.5 * a + rng.normal(size=n)
    c = -1.0 * b + 0.2 * a + rng.normal(size=n)
    return pd.DataFrame({"a": a, "b": b, "c": c})


@pytest.fixture
def one_thread():
    """Tiny torch linear algebra (NUTS on small models, 2x2 Cholesky) on a shared, loaded CPU: one torch thread
    is far faster than the thread pool, whose start-up costs more than the work."""
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


# The longest tests (each notebook in a kernel of its own, JupyterLab in a browser) go first, so that
# pytest-xdist's workers do not end the run waiting on one of them while the other sits idle.
_LONG_FIRST = ("test_notebook_runs_in_quick_mode_and_plots", "test_browser.py")


def pytest_collection_modifyitems(config, items):
    items.sort(key=lambda item: not any(mark in item.nodeid for mark in _LONG_FIRST))


def pytest_report_header(config):
    """Which BLAS kernels and how many threads this run uses: the tests must hold under any of them."""
    import numpy  # noqa: F401  (loads OpenBLAS, so threadpoolctl sees it)
    import torch
    from threadpoolctl import threadpool_info

    blas = sorted({f"{i['internal_api']}:{i.get('architecture')}:{i['num_threads']}" for i in threadpool_info()})
    return [f"bnrl: BLAS {', '.join(blas)}; torch threads {torch.get_num_threads()}; "
            f"OPENBLAS_CORETYPE={os.environ.get('OPENBLAS_CORETYPE', '(unset)')}"]
