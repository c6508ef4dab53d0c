#!/usr/bin/env bash
# Sets up pamlab on this machine and runs it. With no arguments: the paper's study, rerun in simulation,
# written to reports/latest/report.md. Any arguments go to the pamlab command line instead.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
if [ "$#" -eq 0 ]; then
  set -- reproduce --out reports/latest
fi
exec .venv/bin/pamlab "$@"
