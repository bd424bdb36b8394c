#!/usr/bin/env bash
# The Python package's tests on a fresh virtual environment: creates it,
# builds and installs ./python with pip (maturin compiles the Rust core),
# then runs pytest on python/tests. Exits non-zero on any failure, including
# pytest finding no test (its exit status 5).
#
#   bash python/ci.sh            # the venv goes to python/.venv-ci, made anew
#   PYTHON=python3.12 bash python/ci.sh
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
venv="$here/.venv-ci"
python="${PYTHON:-python3}"

rm -rf "$venv"
"$python" -m venv "$venv"
"$venv/bin/python" -m pip install --quiet --upgrade pip
"$venv/bin/python" -m pip install --quiet "$here" pytest gymnasium numpy mypy

# From outside the source tree, so that `import horde` finds the installed package.
cd "$venv"
status=0
"$venv/bin/python" -m pytest -p no:cacheprovider "$here/tests" || status=$?
if [ "$status" -eq 5 ]; then
    echo "python/ci.sh: pytest collected no tests" >&2
fi
exit "$status"
