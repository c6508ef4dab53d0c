#!/usr/bin/env bash
# Creates .venv, installs pamlab with its test tools and compiles its numba kernels. Re-running is cheap:
# it reinstalls only when pyproject.toml changed since the last install, and compiles only when that or
# pamcore changed.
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
# the numba kernels, compiled into their cache (~/.cache/pamlab/numba/, keyed by pamcore's sources) once per
# change of pamcore or of the installed packages: else the first start compiles them, a minute and more on
# a loaded machine, against the control process's start limit (PAMLAB_START_TIMEOUT_S)
compiled=.venv/.pamlab-compiled
kernels=$( (cat pyproject.toml; find pamcore -name '*.py' -print0 | sort -z | xargs -0 cat) | sha256sum | cut -c1-16)
if [ ! -f "$compiled" ] || [ "$(cat "$compiled")" != "$kernels" ]; then
  .venv/bin/python -m app.precompile
  echo "$kernels" > "$compiled"
fi
# the operator panel's front-end packages (uPlot), served by pamlab serve from static/node_modules
if [ ! -d static/node_modules/uplot ] || [ static/package-lock.json -nt static/node_modules/.package-lock.json ]; then
  (cd static && npm ci --silent --no-audit --no-fund)
fi
