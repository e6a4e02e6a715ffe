"""Install metadata, environment.yml, Makefile and CI stay consistent with each other and the README."""

import tomllib
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())


def test_torch_is_pinned_exactly():
    deps = PYPROJECT["project"]["dependencies"]
    torch = [d for d in deps if d.replace(" ", "").startswith("torch")]
    assert torch == ["torch==2.13.0"], "a looser torch pin pulls a multi-GB CUDA build"


def test_every_dependency_has_a_lower_bound_or_pin():
    project = PYPROJECT["project"]
    reqs = list(project["dependencies"]) + [r for extra in project["optional-dependencies"].values() for r in extra]
    for req in reqs:
        assert any(op in req for op in (">=", "==")), f"{req} has no lower bound"


def test_environment_yml_matches_pyproject():
    env = yaml.safe_load((ROOT / "environment.yml").read_text())
    deps = env["dependencies"]
    assert "python=3.11" in deps and "pip" in deps
    pip = next(d["pip"] for d in deps if isinstance(d, dict))
    assert pip == ["-e .[notebooks,dev]"]
    extras = set(PYPROJECT["project"]["optional-dependencies"])
    assert {"notebooks", "dev"} <= extras
    assert PYPROJECT["project"]["requires-python"] == ">=3.11"


def test_ci_runs_the_readme_test_command():
    readme = (ROOT / "README.md").read_text()
    ci = (ROOT / ".ci" / "run").read_text()
    assert "make test" in readme and "make demo" in readme
    assert "make test" in ci.splitlines()[-1]
    make = (ROOT / "Makefile").read_text()
    for target in ("demo:", "test:", "lab:", "bench:"):
        assert target in make
    assert "ruff check bnrl tests" in make and "notebooks/*.py" in make
    assert "--ip=127.0.0.1" in make and "token" in make.lower()


def test_console_script_points_at_cli():
    assert PYPROJECT["project"]["scripts"]["bnrl"] == "bnrl.cli:main"


# ----------------------------------------------------------------------------------------------------------
# the lock: `make install` installs exactly requirements.lock, and the lock answers pyproject.toml
# ----------------------------------------------------------------------------------------------------------
LOCK = ROOT / "requirements.lock"


def _canonical(name: str) -> str:
    import re

    return re.sub(r"[-_.]+", "-", name).lower()


def _locked() -> dict[str, str]:
    import re

    pins = {}
    for line in LOCK.read_text().splitlines():
        if m := re.match(r"^([A-Za-z0-9][A-Za-z0-9._-]*)==([^\s\\;]+)", line):
            pins[_canonical(m.group(1))] = m.group(2)
    return pins


def test_lock_pins_every_requirement_of_pyproject_with_hashes():
    from packaging.requirements import Requirement

    pins = _locked()
    text = LOCK.read_text()
    assert "--hash=sha256:" in text and "--index-url" not in text and "--find-links" not in text
    project = PYPROJECT["project"]
    reqs = list(project["dependencies"]) + list(project["optional-dependencies"]["notebooks"]) + list(
        project["optional-dependencies"]["dev"]
    )
    for raw in reqs:
        req = Requirement(raw)
        name = _canonical(req.name)
        assert name in pins, f"{req.name} is in pyproject.toml but not in requirements.lock: run `make lock`"
        assert req.specifier.contains(pins[name], prereleases=True), (
            f"requirements.lock pins {req.name}=={pins[name]}, outside pyproject.toml's {req.specifier}: "
            "run `make lock`"
        )
    assert pins["torch"].startswith("2.13.0"), "the lock must keep the CPU build of torch 2.13.0"


def test_installed_set_is_exactly_the_lock():
    """What `make install` put in this interpreter's environment is the lock, version for version: no
    package missing, none at another version, none extra (bnrl itself aside)."""
    import sysconfig
    from importlib.metadata import distributions

    pins = _locked()
    # The environment's own site-packages, not sys.path: ray puts its vendored packages (colorama among them)
    # on sys.path once a test has imported it, and those are ray's files, not installs.
    site = sorted({sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]})
    installed = {_canonical(d.metadata["Name"]): d.version for d in distributions(path=site)}
    installed.pop("bnrl", None)
    wrong = {n: (v, installed.get(n)) for n, v in pins.items() if installed.get(n) != v}
    extra = sorted(set(installed) - set(pins))
    assert not wrong, f"installed versions differ from requirements.lock (locked, installed): {wrong}"
    assert not extra, f"installed but not in requirements.lock: {extra}; install with `make install`"
