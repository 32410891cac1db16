# What CI (.ci/run) checks before the tests, with the tools installed by `pip install -e '.[dev]'`
# (local hooks: the versions are the environment's, the same as CI's).
# Install once: pip install pre-commit && pre-commit install
repos:
  - repo: local
    hooks:
      - id: ruff-check
        name: ruff check
        entry: ruff check
        language: system
        types_or: [python, pyi]
      - id: ruff-format
        name: ruff format --check (Python files and the code blocks in docs/*.md)
        entry: ruff format --check
        language: system
        pass_filenames: false
      - id: mypy
        name: mypy (the packages set in pyproject.toml)
        entry: mypy
        language: system
        pass_filenames: false
        types_or: [python, pyi]
