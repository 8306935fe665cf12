# pre-commit hooks: the same three checks as scripts/lint.sh, run with the pinned tools of .venv
# (scripts/bootstrap.sh installs them), so no hook environment is downloaded.
#   .venv/bin/pre-commit install          # once per clone
#   .venv/bin/pre-commit run --all-files  # by hand
repos:
  - repo: local
    hooks:
      - id: ruff-check
        name: ruff check
        entry: .venv/bin/ruff check --force-exclude
        language: system
        types_or: [python, pyi]
      - id: ruff-format
        name: ruff format --check
        entry: .venv/bin/ruff format --check --force-exclude
        language: system
        types_or: [python, pyi]
      - id: mypy
        name: mypy (files listed in pyproject.toml)
        entry: .venv/bin/mypy
        language: system
        # mypy checks the [tool.mypy] files as a whole, not the staged files one by one
        pass_filenames: false
        types_or: [python, pyi, toml]
