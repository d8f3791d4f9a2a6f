# Software of every rule: the granular package and its dependencies (pyproject.toml).
# Used only with `--software-deployment-method conda` (`--sdm conda`); the default is the
# environment snakemake runs in, where `pip install -e .` has installed `granular`.
channels:
  - conda-forge
dependencies:
  - python=3.11
  - numpy>=1.26
  - numba>=0.59
  - scipy>=1.11
  - pandas>=2.1
  - pyarrow>=14
  - matplotlib>=3.8
  - pip
  - pip:
      # the repository root, two levels above this file
      - -e ../..
