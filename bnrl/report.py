"""Execute the tutorial notebooks and render them as a browsable HTML report.

The jupytext ``py:percent`` files in ``notebooks/`` are the reviewed source: each is read with jupytext,
executed with nbclient in a fresh kernel (quick mode sets ``BNRL_QUICK=1`` for the kernel), and rendered
with nbconvert's HTML exporter, plots embedded inline. ``index.html`` links one page per notebook with its
status, run time, one-line headline result and a thumbnail of its main figure, then a table that sets the
paper's claims beside what bnrl measured. Every file is written atomically; a failing notebook is reported,
not hidden.

A notebook states its headline and claims by calling :func:`headline` and :func:`claim` with text it computed
(from its own run or a shipped full-run summary); its main figure is the first figure of the cell tagged
``main-figure`` (jupytext: ``# %% tags=["main-figure"]``), else its last figure.
"""

from __future__ import annotations

import base64
import html
import json
import os
import shutil
import tempfile
import time
from contextlib import contextmanager, nullcontext
from dataclasses import dataclass, field
from pathlib import Path

from tqdm.auto import tqdm

from bnrl.config import QUICK_ENV
from bnrl.errors import BnrlError, ConfigError
from bnrl.io import atomic_write_text


class NotebookExecutionError(BnrlError):
    """A notebook raised while it ran."""


HEADLINE_MARK = "bnrl-headline: "
CLAIM_MARK = "bnrl-claim: "
MAIN_FIGURE_TAG = "main-figure"


def headline(text: str) -> None:
    """Print the notebook's one-line headline result, which the report's index shows beside its name."""
    print(HEADLINE_MARK + " ".join(str(text).split()))


def claim(paper: str, measured: str, where: str = "") -> None:
    """Print one row of the report's claims table: what the paper claims, what bnrl measured, and where the
    measurement comes from (a benchmark command or shipped file; the notebook itself is linked anyway)."""
    print(CLAIM_MARK + json.dumps({"paper": str(paper), "measured": str(measured), "where": str(where)}))


@dataclass
class NotebookResult:
    name: str
    source: Path
    page: Path
    seconds: float
    ok: bool
    error: str = ""
    n_figures: int = 0
    headline: str = ""
    claims: list[dict] = field(default_factory=list)
    thumbnail: str = ""  # file name beside index.html, "" when the notebook drew nothing


@dataclass
class ReportSummary:
    index: Path
    results: list[NotebookResult] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return all(r.ok for r in self.results)

    def lines(self) -> list[str]:
        out = [f"report: {self.index}"]
        for r in self.results:
            state = "ok" if r.ok else "FAILED"
            out.append(f"  {r.name:<40} {state:<6} {r.seconds:6.1f} s  {r.n_figures} figure(s)")
            if r.error:
                out.append(f"    {r.error}")
        n_ok = sum(r.ok for r in self.results)
        out.append(f"{n_ok}/{len(self.results)} notebooks ran without error")
        return out


def discover_notebooks(directory: str | os.PathLike = "notebooks") -> list[Path]:
    """The tutorial notebooks: ``NN_name.py`` jupytext files in ``directory``, in name order."""
    directory = Path(directory)
    if not directory.is_dir():
        raise ConfigError(f"notebook folder {directory} does not exist; run from the repository root or pass --notebooks")
    found = sorted(p for p in directory.glob("[0-9][0-9]_*.py"))
    if not found:
        raise ConfigError(f"no notebooks (files named NN_name.py) in {directory}")
    return found


@contextmanager
def _env(**values: str):
    old = {k: os.environ.get(k) for k in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def execute_notebook(source: str | os.PathLike, quick: bool = True, timeout: int = 900):
    """Run one jupytext notebook in a fresh kernel and return the executed ``nbformat`` notebook.

    Raises :class:`NotebookExecutionError` naming the notebook and the failing cell's error.
    """
    import jupytext
    from nbclient import NotebookClient
    from nbclient.exceptions import CellExecutionError
    from traitlets.config import Config

    source = Path(source)
    nb = jupytext.read(source)
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    # The kernel logs at ERROR only: ipykernel otherwise prints "Kernel is running over TCP without encryption"
    # for every notebook, noise in `make demo` that says nothing about the notebook (the kernel listens on
    # 127.0.0.1 with a per-kernel HMAC key). Errors in cells still arrive as cell outputs.
    # Over TCP, kernels started at the same moment by different processes (pytest-xdist workers, two
    # `bnrl report` runs) can be handed the same free ports; a client then waits for ever on a reply that went
    # to the other kernel. IPC sockets under a folder of this call's own cannot clash (the path is absolute:
    # the kernel runs in the notebook's folder, the client here).
    sockets = tempfile.TemporaryDirectory(prefix="bnrl-kernel-") if os.name == "posix" else None
    config = Config({"KernelManager": {"transport": "ipc", "ip": os.path.join(sockets.name, "k")}}) if sockets \
        else Config()
    client = NotebookClient(nb, timeout=timeout, kernel_name="python3", config=config,
                            extra_arguments=["--IPKernelApp.log_level=ERROR"],
                            resources={"metadata": {"path": str(source.parent.resolve())}})
    with sockets or nullcontext(), _env(**{QUICK_ENV: "1" if quick else "0",
                                           "MPLBACKEND": "module://matplotlib_inline.backend_inline"}):
        try:
            client.execute()
        except CellExecutionError as err:
            lines = [ln for ln in str(err).splitlines() if ln.strip()]
            failure = NotebookExecutionError(f"{source.name}: {lines[-1] if lines else err}")
            failure.notebook = nb  # executed up to the failing cell, its traceback in that cell's output
            raise failure from err
    return nb


def _count_figures(nb) -> int:
    return sum(
        1 for cell in nb.cells if cell.cell_type == "code" for out in cell.get("outputs", [])
        if "image/png" in out.get("data", {})
    )


def _stdout(nb) -> list[str]:
    lines = []
    for cell in nb.cells:
        if cell.cell_type == "code":
            for out in cell.get("outputs", []):
                if out.get("output_type") == "stream" and out.get("name") == "stdout":
                    lines += out.get("text", "").splitlines()
    return lines


def notebook_marks(nb) -> tuple[str, list[dict]]:
    """The headline (the last one printed) and the claims a notebook printed through :func:`headline` and
    :func:`claim`."""
    heads = [ln[len(HEADLINE_MARK):] for ln in _stdout(nb) if ln.startswith(HEADLINE_MARK)]
    claims = [json.loads(ln[len(CLAIM_MARK):]) for ln in _stdout(nb) if ln.startswith(CLAIM_MARK)]
    return (heads[-1] if heads else ""), claims


def main_figure(nb) -> bytes | None:
    """PNG bytes of the notebook's main figure: the first figure of the cell tagged ``main-figure``, else the
    last figure it drew; ``None`` without figures."""
    tagged, last = None, None
    for cell in nb.cells:
        if cell.cell_type != "code":
            continue
        for out in cell.get("outputs", []):
            data = out.get("data", {}).get("image/png")
            if data:
                last = data
                if tagged is None and MAIN_FIGURE_TAG in cell.get("metadata", {}).get("tags", []):
                    tagged = data
    chosen = tagged or last
    return base64.b64decode(chosen) if chosen else None


def build_report(notebooks: str | os.PathLike = "notebooks", out: str | os.PathLike = "reports",
                 quick: bool = True, timeout: int = 900) -> ReportSummary:
    """Execute every notebook and write ``out/index.html`` plus one page per notebook."""
    from nbconvert import HTMLExporter

    out = Path(out)
    exporter = HTMLExporter(template_name="lab", mathjax_url=_install_mathjax(out))
    summary = ReportSummary(index=out / "index.html")
    for source in tqdm(discover_notebooks(notebooks), desc="notebooks", unit="nb"):
        page = out / f"{source.stem}.html"
        start = time.perf_counter()
        try:
            nb = execute_notebook(source, quick=quick, timeout=timeout)
            ok, error = True, ""
        except NotebookExecutionError as err:
            nb, ok, error = getattr(err, "notebook", None), False, str(err)
        seconds = time.perf_counter() - start
        head, claims, thumb = "", [], ""
        if nb is not None:
            body, _ = exporter.from_notebook_node(nb)
            n_fig = _count_figures(nb)
            head, claims = notebook_marks(nb)
            png = main_figure(nb)
            if png is not None:
                thumb = f"_thumbs/{source.stem}.png"
                _atomic_write_bytes(out / thumb, png)
        else:
            body = (f"<html><body><h1>{html.escape(source.stem)}</h1><p>failed:</p>"
                    f"<pre>{html.escape(error)}</pre></body></html>")
            n_fig = 0
        atomic_write_text(page, body)
        summary.results.append(NotebookResult(source.stem, source, page, seconds, ok, error, n_fig, head, claims,
                                              thumb))
    atomic_write_text(summary.index, _index_html(summary, quick))
    return summary


def _install_mathjax(out: Path) -> str:
    """Copy MathJax (shipped by the ``jupyter-server-mathjax`` package) beside the pages, so equations render
    offline; returns the URL the pages load it from."""
    import jupyter_server_mathjax

    dst = out / "_mathjax"
    if not (dst / "MathJax.js").exists():
        shutil.copytree(Path(jupyter_server_mathjax.__file__).parent / "static", dst, dirs_exist_ok=True)
    return "_mathjax/MathJax.js?config=TeX-AMS-MML_HTMLorMML-full,Safe"


def _atomic_write_bytes(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    with os.fdopen(fd, "wb") as fh:
        fh.write(data)
    os.replace(tmp, path)


def _index_html(summary: ReportSummary, quick: bool) -> str:
    def thumb(r: NotebookResult) -> str:
        if not r.thumbnail:
            return ""
        return (f"<a href='{html.escape(r.page.name)}'><img class='thumb' src='{html.escape(r.thumbnail)}' "
                f"alt='main figure of {html.escape(r.name)}'></a>")

    rows = "\n".join(
        f"<tr><td>{thumb(r)}</td><td><a href='{html.escape(r.page.name)}'>{html.escape(r.name)}</a>"
        f"<div class='head'>{html.escape(r.headline)}</div></td>"
        f"<td class='{'ok' if r.ok else 'fail'}'>{'ok' if r.ok else 'failed'}</td>"
        f"<td>{r.seconds:.1f} s</td><td>{r.n_figures}</td><td>{html.escape(r.error)}</td></tr>"
        for r in summary.results
    )
    claims = "\n".join(
        f"<tr><td>{html.escape(c['paper'])}</td><td>{html.escape(c['measured'])}</td>"
        f"<td><a href='{html.escape(r.page.name)}'>{html.escape(r.name)}</a>"
        f"{'<br><code>' + html.escape(c['where']) + '</code>' if c.get('where') else ''}</td></tr>"
        for r in summary.results for c in r.claims
    )
    mode = "quick mode (BNRL_QUICK=1: shortened loops)" if quick else "full mode"
    return f"""<!doctype html>
<html><head><meta charset="utf-8"><title>bnrl report</title>
<style>body{{font-family:sans-serif;max-width:60em;margin:2em auto}}td,th{{padding:.3em 1em;text-align:left}}
.ok{{color:green}}.fail{{color:#b00}}.thumb{{width:220px;border:1px solid #ccc}}.head{{color:#333;font-size:.9em;
margin-top:.3em}}td{{vertical-align:top}}</style></head>
<body><h1>bnrl tutorial report</h1>
<p>Notebooks executed in {mode} on {time.strftime('%Y-%m-%d %H:%M:%S')}.</p>
<table><tr><th>main figure</th><th>notebook and headline</th><th>status</th><th>time</th><th>figures</th>
<th>error</th></tr>
{rows}
</table>
<h2>The paper's claims beside what bnrl measured</h2>
<table><tr><th>the paper claims</th><th>bnrl measured</th><th>from</th></tr>
{claims or "<tr><td colspan='3'>no notebook stated a claim</td></tr>"}
</table></body></html>
"""
