# The checks .ci/run makes before the tests, run locally at each commit:
#   python3 -m pip install pre-commit ruff mypy && pre-commit install
# Local hooks (language: system) run the ruff and mypy of this environment with pyproject.toml's settings,
# the same commands as .ci/run, so a commit that passes here passes there.
repos:
  - repo: local
    hooks:
      - id: ruff-check
        name: ruff check
        entry: python3 -m ruff check
        language: system
        types: [python]
      - id: ruff-format
        name: ruff format --check
        entry: python3 -m ruff format --check
        language: system
        types: [python]
      - id: mypy
        name: mypy (pyproject.toml's [tool.mypy] files)
        entry: python3 -m mypy
        language: system
        pass_filenames: false
        types: [python]
