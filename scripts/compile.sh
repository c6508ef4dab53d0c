#!/usr/bin/env bash
# Compiles the numba kernels into their cache (~/.cache/pamlab/numba/, keyed by pamcore's sources) once per
# change of pamcore or of the installed packages: else the first start compiles them, a minute and more on
# a loaded machine, against the control process's start limit (PAMLAB_START_TIMEOUT_S). Run by
# scripts/setup.sh; scripts/test.sh runs it beside the linters, which need no kernels.
set -euo pipefail
cd "$(dirname "$0")/.."
compiled=.venv/.pamlab-compiled
kernels=$( (cat pyproject.toml; find pamcore -name '*.py' -print0 | sort -z | xargs -0 cat) | sha256sum | cut -c1-16)
if [ ! -f "$compiled" ] || [ "$(cat "$compiled")" != "$kernels" ]; then
  .venv/bin/python -m app.precompile
  echo "$kernels" > "$compiled"
fi
