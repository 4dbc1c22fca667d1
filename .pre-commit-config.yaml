# pre-commit install   (once; pip install -e ".[dev]" brings pre-commit, ruff, mypy and
# clang-format's hooks run from the environment, so nothing is downloaded)
repos:
  - repo: local
    hooks:
      - id: ruff
        name: ruff check
        entry: ruff check --fix
        language: system
        types: [python]
      - id: ruff-format
        name: ruff format
        entry: ruff format
        language: system
        types: [python]
      - id: clang-format
        name: clang-format
        entry: clang-format -i
        language: system
        types_or: [c, c++]
      - id: mypy
        name: mypy (python/star)
        entry: mypy
        language: system
        pass_filenames: false
        files: ^python/star/
