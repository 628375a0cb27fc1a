# The software of every rule: Python 3.11 and the vicdmp package with its
# pinned-by-range dependencies (pyproject.toml). Used by `snakemake --use-conda`;
# the default route is the venv of the README.
channels:
  - conda-forge
dependencies:
  - python=3.11
  - pip
  - pip:
      - -e ../..
