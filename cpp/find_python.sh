# Sourced by the sanitizer scripts: sets $py, the Python that owns the cmeel-eigen and
# pybind11 installs (their headers and CMake files come from PyPI): $PYTHON, else the
# active virtual environment's, else python3 on PATH.
if [ -n "${PYTHON:-}" ]; then
  py="$PYTHON"
elif [ -n "${VIRTUAL_ENV:-}" ] && [ -x "$VIRTUAL_ENV/bin/python" ]; then
  py="$VIRTUAL_ENV/bin/python"
else
  py="$(command -v python3 || command -v python)"
fi
