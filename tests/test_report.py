"""The report builder on two tiny notebooks: one that plots, one that fails."""

import textwrap

import pytest

from bnrl.errors import ConfigError
from bnrl.report import build_report, discover_notebooks


def _write(path, body):
    path.write_text(textwrap.dedent(body))


@pytest.fixture
def nbdir(tmp_path):
    d = tmp_path / "nbs"
    d.mkdir()
    _write(d / "01_plot.py", """\
        # %% [markdown]
        # # A plot
        # %%
        import os
        import matplotlib.pyplot as plt
        print("quick", os.environ["BNRL_QUICK"])
        plt.plot([0, 1], [1, 0]); plt.show()
        """)
    _write(d / "02_fails.py", """\
        # %%
        raise RuntimeError("boom in cell two")
        """)
    (d / "helper.py").write_text("x = 1\n")  # not NN_name.py: not a notebook
    return d


def test_report_writes_index_and_pages(nbdir, tmp_path):
    out = tmp_path / "reports"
    summary = build_report(nbdir, out, quick=True, timeout=120)
    names = [r.name for r in summary.results]
    assert names == ["01_plot", "02_fails"]
    ok, bad = summary.results
    assert ok.ok and ok.n_figures == 1
    assert not bad.ok and "boom in cell two" in bad.error
    assert not summary.ok
    index = (out / "index.html").read_text()
    assert "01_plot.html" in index and "02_fails.html" in index and "failed" in index
    page = (out / "01_plot.html").read_text()
    assert "data:image/png;base64" in page  # plots inline
    assert "quick 1" in page
    assert "_mathjax/MathJax.js" in page and (out / "_mathjax" / "MathJax.js").exists()  # equations offline
    assert "boom in cell two" in (out / "02_fails.html").read_text()
    assert not list(out.glob(".*.tmp"))  # atomic writes leave no temporaries
    text = "\n".join(summary.lines())
    assert "1/2 notebooks ran without error" in text


def test_report_full_mode_sets_flag(nbdir, tmp_path):
    (nbdir / "02_fails.py").unlink()
    build_report(nbdir, tmp_path / "r", quick=False, timeout=120)
    assert "quick 0" in (tmp_path / "r" / "01_plot.html").read_text()


def test_discover_errors(tmp_path):
    with pytest.raises(ConfigError, match="does not exist"):
        discover_notebooks(tmp_path / "missing")
    with pytest.raises(ConfigError, match="no notebooks"):
        discover_notebooks(tmp_path)


def test_report_prints_the_progress_bar_and_summary_only(nbdir, tmp_path):
    """`make demo`'s output: no kernel warnings (the kernel talks over private Unix sockets, not plain TCP)."""
    import subprocess
    import sys

    (nbdir / "02_fails.py").unlink()
    proc = subprocess.run([sys.executable, "-m", "bnrl.cli", "report", "--quick", "--notebooks", str(nbdir),
                           "--out", str(tmp_path / "rep")], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "without encryption" not in proc.stderr + proc.stdout
    assert "WARNING" not in proc.stderr + proc.stdout
    assert "1/1 notebooks ran without error" in proc.stdout
    leftovers = [ln for ln in proc.stderr.replace("\r", "\n").splitlines() if ln.strip()]
    assert all(ln.startswith("notebooks:") for ln in leftovers), leftovers


def test_index_shows_headline_main_figure_and_claims(tmp_path):
    d = tmp_path / "nbs"
    d.mkdir()
    _write(d / "01_marks.py", """\
        # %%
        import matplotlib.pyplot as plt
        from bnrl.report import claim, headline
        plt.figure(figsize=(2, 2)); plt.plot([0, 1], [0, 1], color="red"); plt.show()
        # %% tags=["main-figure"]
        plt.figure(figsize=(3, 1)); plt.plot([0, 1], [1, 0]); plt.show()
        headline("first draft")
        headline("RLSS_P median SHD <0> & friends")
        # %%
        plt.figure(figsize=(2, 2)); plt.plot([0, 1], [1, 1]); plt.show()
        claim("Fig 9: RLSS_P beats PC", "median SHD 0 vs 23", where="bnrl bench structure --ship")
        """)
    _write(d / "02_plain.py", """\
        # %%
        print("nothing to mark")
        """)
    out = tmp_path / "rep"
    summary = build_report(d, out, quick=True, timeout=120)
    marks, plain = summary.results
    assert marks.headline == "RLSS_P median SHD <0> & friends"  # the last headline wins
    assert marks.claims == [{"paper": "Fig 9: RLSS_P beats PC", "measured": "median SHD 0 vs 23",
                             "where": "bnrl bench structure --ship"}]
    from PIL import Image

    with Image.open(out / marks.thumbnail) as img:  # the tagged cell's figure: 3 x 1 inches, not 2 x 2
        assert img.width > 2 * img.height
    assert plain.thumbnail == "" and plain.headline == "" and plain.claims == []
    index = (out / "index.html").read_text()
    assert "RLSS_P median SHD &lt;0&gt; &amp; friends" in index  # escaped
    assert "_thumbs/01_marks.png" in index and "median SHD 0 vs 23" in index
    assert "bnrl bench structure --ship" in index and "01_marks.html" in index
