# conda users: `conda env create -f environment.yml && conda activate bnrl`
# Kept consistent with pyproject.toml by tests/test_packaging.py.
name: bnrl
channels:
  - conda-forge
dependencies:
  - python=3.11
  - pip
  - pip:
      - -e .[notebooks,dev]
