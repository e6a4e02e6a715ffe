"""End to end in a real browser: JupyterLab serves notebook 04, headless Chromium runs it, a user changes a
dropdown of the what-if panel, and the displayed posterior changes.

Needs Debian's ``chromium`` (``apt-get install chromium``; ``.ci/run`` installs it) driven by Playwright's
Python package with ``executable_path``; no browser is downloaded. ``BNRL_CHROMIUM`` overrides the path.

Where chromium is missing (a bare laptop), the test is SKIPPED with a loud reason, so `make test` passes with
only Python 3.11. CI's ``.ci/run`` installs chromium and sets ``BNRL_REQUIRE_BROWSER=1``, which turns a missing
browser into a failure: CI can never go green without having run it.
"""

import contextlib
import json
import os
import secrets
import shutil
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
                 "--disable-sync", "--no-first-run", "--disable-dev-shm-usage"]


def find_chromium() -> str | None:
    """The chromium executable to drive: ``BNRL_CHROMIUM`` if it names a file, else ``chromium`` on PATH."""
    override = os.environ.get("BNRL_CHROMIUM")
    if override:
        return override if Path(override).is_file() else None
    return shutil.which("chromium")


MISSING = ("Debian's chromium is missing, so the real-browser test {test} did NOT run "
           "(apt-get install chromium, or set BNRL_CHROMIUM; CI requires it via BNRL_REQUIRE_BROWSER=1)")


@pytest.fixture
def chromium(request) -> str:
    """Debian's chromium, or a loud skip naming the test that needs it (a failure under BNRL_REQUIRE_BROWSER=1)."""
    path = find_chromium()
    if path is None:
        message = MISSING.format(test=request.node.name)
        if os.environ.get("BNRL_REQUIRE_BROWSER") == "1":
            pytest.fail(message)
        pytest.skip(message)
    return path


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def run_lab(tmp_path: Path, work: Path):
    """JupyterLab serving the folder ``work`` on a free port with a fresh token, in quick mode, its settings
    and runtime files under ``tmp_path``: yields ``(base URL, token)``."""
    port, token = _free_port(), secrets.token_hex(16)
    env = {**os.environ, "BNRL_QUICK": "1", "JUPYTER_RUNTIME_DIR": str(tmp_path / "rt"),
           "JUPYTER_CONFIG_DIR": str(tmp_path / "cfg"), "JUPYTERLAB_SETTINGS_DIR": str(tmp_path / "settings"),
           "JUPYTERLAB_WORKSPACES_DIR": str(tmp_path / "ws")}
    log = open(tmp_path / "lab.log", "w")  # noqa: SIM115
    proc = subprocess.Popen(
        [sys.executable, "-m", "jupyter", "lab", "--no-browser", "--ip=127.0.0.1", f"--port={port}",
         f"--IdentityProvider.token={token}", f"--ServerApp.root_dir={work}", "--LabApp.news_url=",
         *(["--allow-root"] if os.geteuid() == 0 else []),
         "--LabApp.check_for_updates_class=jupyterlab.NeverCheckForUpdate"],
        env=env, stdout=log, stderr=subprocess.STDOUT,
    )
    base = f"http://127.0.0.1:{port}"
    try:
        deadline = time.time() + 90
        while True:
            try:
                urllib.request.urlopen(f"{base}/api/status?token={token}", timeout=2)
                break
            except OSError:
                if proc.poll() is not None or time.time() > deadline:
                    raise RuntimeError("JupyterLab did not start:\n" + (tmp_path / "lab.log").read_text()) from None
                time.sleep(0.5)
        yield base, token
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
        log.close()


@pytest.fixture
def lab(tmp_path, chromium):
    work = tmp_path / "nb"
    work.mkdir()
    shutil.copy(ROOT / "notebooks" / "04_what_if_queries.ipynb", work)
    with run_lab(tmp_path, work) as server:
        yield server


def _diagnose(page, folder: Path) -> str:
    """What the page shows when a wait times out: a screenshot, and any error text in the outputs."""
    shot = folder / "browser_failure.png"
    page.screenshot(path=str(shot), full_page=True)
    errors = page.evaluate(
        "() => Array.from(document.querySelectorAll('.jp-OutputArea-output, .jp-Dialog'))"
        ".map(e => e.innerText).filter(t => /Error|Traceback|Kernel|Select/.test(t)).slice(-3)")
    status = page.evaluate("() => document.querySelector('.jp-Notebook-ExecutionIndicator')?.dataset?.status")
    return f"kernel status {status!r}; screenshot {shot}; error outputs: {errors}"


def test_what_if_panel_reacts_in_jupyterlab(chromium, lab, tmp_path):
    from playwright.sync_api import TimeoutError as PlaywrightTimeout
    from playwright.sync_api import sync_playwright

    base, token = lab
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium, args=CHROMIUM_ARGS, headless=True)
        try:
            page = browser.new_page(viewport={"width": 1400, "height": 1000})
            try:
                before, after = _drive(page, base, token)
            except PlaywrightTimeout as err:
                raise AssertionError(f"{err}\n{_diagnose(page, tmp_path)}") from None
        finally:
            browser.close()
    assert "P(lung | xray=yes)" in before
    assert "P(lung | smoke=yes, xray=yes)" in after or "P(lung | xray=yes, smoke=yes)" in after
    numbers = lambda text: [ln for ln in text.splitlines() if ln.strip().startswith(("yes", "no"))]  # noqa: E731
    assert numbers(before) != numbers(after), (before, after)


def _start_session(base: str, token: str, path: str) -> None:
    """Start the notebook's kernel through the REST API, so Lab attaches to it instead of asking which kernel
    to start (it asks when its kernelspecs arrive after the notebook opens, as on a loaded machine)."""
    body = json.dumps({"path": path, "type": "notebook", "name": "", "kernel": {"name": "python3"}}).encode()
    req = urllib.request.Request(f"{base}/api/sessions", data=body, method="POST",
                                 headers={"Authorization": f"token {token}", "Content-Type": "application/json"})
    urllib.request.urlopen(req, timeout=60).read()


STARTED = ("() => Array.from(document.querySelectorAll('.jp-NotebookPanel .jp-CodeCell .jp-InputPrompt'))"
           ".some(p => /\\[(\\*|\\d+)\\]/.test(p.innerText))")


def open_and_run_all(page, base: str, token: str, path: str, tries: int = 3) -> None:
    """Open the notebook ``path`` in Lab on its own kernel and run all its cells, checking that they started.

    Lab's "Run All Cells" acts on the current notebook, and does nothing while a "Select Kernel" dialog is open
    (Lab can ask which kernel to use even after the kernel reports idle, on a loaded machine): a CI run timed
    out so, with Lab's kernel idle and no cell queued (py-spy stacks of every process, 2026-12-24), and a rerun
    showed the dialog. So each try first accepts such a dialog, focuses the notebook (a click on a code cell's
    prompt), gives the command, and counts the run as started only once a code cell's prompt shows it queued
    or run (``[*]`` or ``[1]``); otherwise it tries again, ``tries`` times in all."""
    from playwright.sync_api import TimeoutError as PlaywrightTimeout

    _start_session(base, token, path)
    page.goto(f"{base}/lab/tree/{path}?token={token}", timeout=90_000)
    page.wait_for_selector(".jp-NotebookPanel .jp-CodeCell", timeout=90_000)
    page.wait_for_selector(".jp-Notebook-ExecutionIndicator[data-status='idle']", timeout=90_000)
    for _ in range(tries):
        dialog = page.locator(".jp-Dialog").filter(has_text="Select Kernel")
        try:
            if dialog.count():  # accept the preferred kernel (Python 3)
                dialog.get_by_role("button", name="Select").click(timeout=10_000)
                page.wait_for_selector(".jp-Dialog", state="detached", timeout=30_000)
            page.locator(".jp-NotebookPanel .jp-CodeCell .jp-InputPrompt").first.click(timeout=10_000)
            page.get_by_role("menuitem", name="Run", exact=True).click(timeout=10_000)
            page.get_by_text("Run All Cells", exact=True).click(timeout=10_000)
            page.wait_for_function(STARTED, timeout=20_000)
            return
        except PlaywrightTimeout:
            continue
    raise PlaywrightTimeout(f"Run All Cells did not start {path}'s code cells in {tries} tries")


def _drive(page, base: str, token: str) -> tuple[str, str]:
    """Open notebook 04, run all cells, read the panel's answer, change a dropdown, read it again."""
    open_and_run_all(page, base, token, "04_what_if_queries.ipynb")
    page.locator(".bnrl-summary").first.wait_for(state="attached", timeout=240_000)
    page.wait_for_function(
        "() => { const s = document.querySelector('.bnrl-summary'); return s && s.innerText.includes('xray=yes'); }",
        timeout=240_000,
    )  # the notebook's last cell sets xray=yes from code
    before = page.evaluate("() => document.querySelector('.bnrl-summary').innerText")
    dropdown = page.locator(".bnrl-state-smoke select").first
    dropdown.scroll_into_view_if_needed(timeout=30_000)
    dropdown.select_option("yes")
    page.wait_for_function(
        "() => document.querySelector('.bnrl-summary').innerText.includes('smoke=yes')", timeout=60_000)
    after = page.evaluate("() => document.querySelector('.bnrl-summary').innerText")
    page.screenshot(path=str(Path(os.environ.get("BNRL_SCREENSHOT_DIR", "/tmp")) / "bnrl_browser_test.png"))
    return before, after


@pytest.mark.parametrize("required", [False, True])
def test_a_missing_browser_is_skipped_loudly_or_fails_when_required(tmp_path, required):
    env = {**os.environ, "BNRL_CHROMIUM": str(tmp_path / "no-such-chromium")}
    env.pop("BNRL_REQUIRE_BROWSER", None)
    if required:
        env["BNRL_REQUIRE_BROWSER"] = "1"
    proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-rs", "-p", "no:cacheprovider",
                           f"{__file__}::test_what_if_panel_reacts_in_jupyterlab"],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=120)
    if required:
        assert proc.returncode == 1 and "1 error" in proc.stdout, proc.stdout
    else:
        assert proc.returncode == 0 and "1 skipped" in proc.stdout, proc.stdout
    assert "chromium is missing" in proc.stdout
    assert "test_what_if_panel_reacts_in_jupyterlab did NOT run" in proc.stdout
