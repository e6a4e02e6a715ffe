"""The belief view in a real browser (Debian's chromium through Playwright, as test_browser.py drives it):
``bnrl serve`` on a model file, and the widget in JupyterLab. A click on a state must change the other
nodes' numbers to what the library's query gives; a do() must leave the intervened node's parents as they
were; the exported query must be one ``bnrl query --query`` answers with the same numbers.

A missing chromium is a loud skip, and a failure under ``BNRL_REQUIRE_BROWSER=1`` (CI), as in
test_browser.py, whose fixtures these tests share.
"""

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import nbformat
import pytest
from test_browser import CHROMIUM_ARGS, _diagnose, chromium, open_and_run_all, run_lab  # noqa: F401 (chromium: a fixture)

from bnrl.cli import run_cli
from bnrl.data import load_network, sample_network
from bnrl.whatif import fit_model, query_model, read_table, save_model

SAMPLES = 200
PARENTS_OF_LUNG = ["smoke"]


@pytest.fixture(scope="module")
def model_file(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("bv")
    sample_network(load_network("asia"), 400, seed=0).to_csv(folder / "asia.csv", index=False)
    path = folder / "model.bif"
    save_model(fit_model(load_network("asia"), read_table(folder / "asia.csv")[1], "discrete"), path)
    return path


@pytest.fixture
def served(model_file):
    proc = subprocess.Popen([sys.executable, "-m", "bnrl.cli", "serve", str(model_file), "--port", "0",
                             "--samples", str(SAMPLES)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        deadline, url, lines = time.time() + 60, None, []
        while url is None:
            line = proc.stdout.readline()
            lines.append(line)
            if line.startswith("open "):
                url = line.split()[1]
            elif (not line and proc.poll() is not None) or time.time() > deadline:
                raise RuntimeError("bnrl serve did not print its URL:\n" + "".join(lines))
        yield url
    finally:
        proc.terminate()
        proc.wait(timeout=20)


def _numbers(page, root: str = "") -> dict:
    """Every state's (mean, lower, upper) as the page draws them: ``{node: {state: (m, l, u)}}``."""
    return page.evaluate("""(root) => {
        const out = {};
        for (const r of document.querySelectorAll(root + " .bnrl-state")) {
          const n = r.dataset.node, s = r.dataset.state;
          (out[n] ||= {})[s] = [Number(r.dataset.mean), Number(r.dataset.lower), Number(r.dataset.upper)];
        }
        return out; }""", root)


def _assert_library_numbers(shown: dict, model_file, evidence, do) -> None:
    for node, states in shown.items():
        if node in evidence or node in do:
            continue
        ans, _ = query_model(model_file, [node], evidence=evidence, do=do, samples=SAMPLES)
        for state, (m, lo, hi) in states.items():
            row = ans.loc[state]
            assert (m, lo, hi) == pytest.approx((row["mean"], row["lower"], row["upper"]), abs=1e-12), (node, state)


def _same(shown: dict, before: dict, node: str) -> None:
    """One node's numbers as before (up to the last bits of a float: a message schedule's rounding)."""
    for state, numbers in shown.items():
        assert numbers == pytest.approx(before[state], abs=1e-12), (node, state)


def _click(page, node, state, shift=False, root=""):
    before = page.evaluate(f"() => document.querySelector('{root} .bnrl-belief').dataset.version")
    page.locator(f"{root} .bnrl-state[data-node='{node}'][data-state='{state}']").click(
        modifiers=["Shift"] if shift else [])
    page.wait_for_function(
        f"(v) => document.querySelector('{root} .bnrl-belief').dataset.version !== v", arg=before, timeout=30_000)


def _browser(p, chromium_path):
    return p.chromium.launch(executable_path=chromium_path, args=CHROMIUM_ARGS, headless=True)


def test_served_page_answers_a_click_and_a_do_as_the_library_does(chromium, served, model_file, tmp_path):  # noqa: F811
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = _browser(p, chromium)
        try:
            page = browser.new_page(viewport={"width": 1200, "height": 900}, accept_downloads=True)
            errors = []
            page.on("pageerror", lambda e: errors.append(str(e)))
            bare = page.goto(served.split("?")[0])
            assert bare.status == 403 and "xray" not in page.content()
            page.goto(served)
            page.wait_for_selector(".bnrl-state[data-node='xray']", timeout=30_000)
            prior = _numbers(page)
            _click(page, "lung", "yes", shift=True)
            assert page.locator(".bnrl-node.intervened[data-node='lung']").count() == 1
            assert page.locator(".bnrl-bv-assignments tr[data-kind='do()'][data-node='lung']").count() == 1
            done = _numbers(page)
            for parent in PARENTS_OF_LUNG:  # do(lung) changes lung's descendants, never its parents
                _same(done[parent], prior[parent], parent)
            assert done["either"] != prior["either"]
            _assert_library_numbers(done, model_file, {}, {"lung": "yes"})
            _click(page, "xray", "yes")
            assert page.locator(".bnrl-node.observed[data-node='xray']").count() == 1
            both = _numbers(page)
            assert both["tub"] != done["tub"]
            for parent in PARENTS_OF_LUNG:  # the arc smoke -> lung is cut: evidence below lung cannot reach smoke
                _same(both[parent], prior[parent], parent)
            _assert_library_numbers(both, model_file, {"xray": "yes"}, {"lung": "yes"})
            page.locator(".bnrl-state[data-node='lung'][data-state='yes']").hover()
            assert "P(lung=yes)" in page.locator(".bnrl-bv-tooltip").inner_text()
            with page.expect_download() as download:
                page.locator(".bnrl-bv-export-query").click()
            exported = tmp_path / "query.json"
            download.value.save_as(exported)
            with page.expect_download() as svg:
                page.locator(".bnrl-bv-export-svg").click()
            assert "<svg" in Path(svg.value.path()).read_text()
            with page.expect_download() as png:
                page.locator(".bnrl-bv-export-png").click()
            assert Path(png.value.path()).read_bytes()[:4] == b"\x89PNG"
            page.locator(".bnrl-bv-reset").click()
            page.wait_for_selector(".bnrl-node.observed", state="detached", timeout=30_000)
            for node, states in _numbers(page).items():
                _same(states, prior[node], node)
            page.screenshot(path=str(Path(os.environ.get("BNRL_SCREENSHOT_DIR", tmp_path)) / "belief_view_page.png"))
            assert not errors, errors
        finally:
            browser.close()
    doc = json.loads(exported.read_text())
    assert doc["evidence"] == {"xray": "yes"} and doc["do"] == {"lung": "yes"}
    code, out, err = run_cli("query", model_file, "--query", exported, "--json")
    assert code == 0, err
    for row in json.loads(out):
        m, lo, hi = both[row["target"]][row["state"]]
        assert (row["mean"], row["lower"], row["upper"]) == pytest.approx((m, lo, hi), abs=1e-9)


def test_widget_in_jupyterlab_answers_a_click_as_the_library_does(chromium, model_file, tmp_path):  # noqa: F811
    from playwright.sync_api import TimeoutError as PlaywrightTimeout
    from playwright.sync_api import sync_playwright

    work = tmp_path / "nb"
    work.mkdir()
    nb = nbformat.v4.new_notebook()
    nb.cells = [nbformat.v4.new_code_cell(
        f"from bnrl.views import BeliefWidget\nview = BeliefWidget({str(model_file)!r}, samples={SAMPLES})\nview")]
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    nbformat.write(nb, work / "view.ipynb")
    with run_lab(tmp_path, work) as (base, token), sync_playwright() as p:
        browser = _browser(p, chromium)
        try:
            page = browser.new_page(viewport={"width": 1400, "height": 1000})
            try:
                open_and_run_all(page, base, token, "view.ipynb")
                page.wait_for_selector(".bnrl-belief .bnrl-state[data-node='xray']", timeout=120_000)
            except PlaywrightTimeout as err:
                raise AssertionError(f"{err}\n{_diagnose(page, tmp_path)}") from None
            prior = _numbers(page, ".jp-OutputArea")
            _click(page, "lung", "yes", shift=True)
            done = _numbers(page)
            _same(done["smoke"], prior["smoke"], "smoke")
            assert done["either"] != prior["either"]
            _click(page, "xray", "yes")
            both = _numbers(page)
            assert both["tub"] != done["tub"]
            _assert_library_numbers(both, model_file, {"xray": "yes"}, {"lung": "yes"})
        finally:
            browser.close()
