# Software of every rule: the dependencies of the granular package (pyproject.toml; the
# versions the project measured are pinned in constraints.txt). Used only with
# `--software-deployment-method conda` (`--sdm conda`); the default is the environment
# snakemake runs in, where `pip install -e ".[workflow]"` has installed `granular`.
# The package itself is installed by granular.post-deploy.sh from GRANULAR_SOURCE (set by
# workflow/Snakefile to the repository root): snakemake copies this file to
# .snakemake/conda/<hash>.yaml before conda reads it, so a relative path here would resolve
# from there (the old `-e ../..` worked only because both folders are two levels deep).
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
