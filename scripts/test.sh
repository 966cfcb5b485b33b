#!/usr/bin/env bash
# Set everything up (idempotent) and run the test suite.
# Two pytest workers, one test file each at a time (--dist loadfile keeps a file's module-scoped
# envs and datasets in one process): many tests wait on worker processes, Ray or sockets, and one
# pytest process kept the two cores only 113 % busy. The longest files go first (tests/conftest.py),
# in that order (--no-loadscope-reorder: xdist would otherwise start with the files of most tests).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
exec .venv/bin/python -m pytest -q -p no:cacheprovider -n 2 --dist loadfile --no-loadscope-reorder --durations=15 "$@"
