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
