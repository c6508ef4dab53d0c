#!/usr/bin/env bash
# Creates .venv, installs pamlab with its test tools and compiles its numba kernels. Re-running is cheap:
# it reinstalls only when pyproject.toml changed since the last install, and compiles only when that or
# pamcore changed. With `--no-compile` it leaves the kernels to the caller (scripts/compile.sh).
set -euo pipefail
cd "$(dirname "$0")/.."

python="${PYTHON:-python3}"
if [ ! -x .venv/bin/python ]; then
  "$python" -m venv .venv
fi
stamp=.venv/.pamlab-installed
want=$(sha256sum pyproject.toml | cut -c1-16)
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
  .venv/bin/python -m pip install --quiet --upgrade pip
  .venv/bin/python -m pip install --quiet -e ".[test]"
  echo "$want" > "$stamp"
fi
# the operator panel's front-end packages (uPlot), served by pamlab serve from static/node_modules
if [ ! -d static/node_modules/uplot ] || [ static/package-lock.json -nt static/node_modules/.package-lock.json ]; then
  (cd static && npm ci --silent --no-audit --no-fund)
fi
# the numba kernels (scripts/compile.sh); `--no-compile` leaves them to the caller (scripts/test.sh)
if [ "${1:-}" != "--no-compile" ]; then
  bash scripts/compile.sh
fi
