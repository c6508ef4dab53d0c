#!/usr/bin/env bash
# Sets up pamlab on this machine and starts the service: the operator panel and API on
# http://127.0.0.1:8000, the 1-kHz control loop on the simulated rig, the run database in ./pamlab.db.
# Any arguments go to the pamlab command line instead (for example: reproduce --out reports/latest).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
if [ "$#" -eq 0 ]; then
  set -- serve
fi
exec .venv/bin/pamlab "$@"
