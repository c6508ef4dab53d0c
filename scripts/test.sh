#!/usr/bin/env bash
# Sets up pamlab and its test tools, starts a throwaway PostgreSQL (unless PAMLAB_TEST_POSTGRES_URL is
# given), then runs the linters and the whole test suite against SQLite and PostgreSQL, in two tiers:
# every test not marked `timing` spread over PAMLAB_TEST_WORKERS pytest-xdist workers (default 2: the
# server tests spend much of their time waiting on their processes), then the `timing` tests one at a
# time beside PAMLAB_TEST_LOAD busy-looping CPU hogs (default 0; CI gives 2, a loaded rig PC).
# Arguments go to pytest instead of the tiers (one run, beside the hogs), e.g.
# `bash scripts/test.sh -m "not server and not browser"` for the fast tier.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh --no-compile
# the numba kernels compile on one core (a minute or two on a cold cache) while the system packages are
# installed and the linters run on the other: they need no kernels; only the tests wait for them
bash scripts/compile.sh &
compiling=$!
pgdir=""
hogs=()
cleanup() {
  if kill -0 "$compiling" 2>/dev/null; then
    pkill -P "$compiling" 2>/dev/null || true
    kill "$compiling" 2>/dev/null || true
  fi
  if [ "${#hogs[@]}" -gt 0 ]; then kill "${hogs[@]}" 2>/dev/null || true; fi
  if [ -n "$pgdir" ]; then bash scripts/postgres.sh stop "$pgdir"; rm -rf "$pgdir"; fi
}
trap cleanup EXIT
# what is missing of Debian's chromium (the panel tests) and PostgreSQL, in one apt-get
missing=()
command -v chromium >/dev/null || missing+=(chromium)
if [ -z "${PAMLAB_TEST_POSTGRES_URL:-}" ] && ! ls -d /usr/lib/postgresql/*/bin >/dev/null 2>&1; then
  missing+=(postgresql)
fi
if [ "${#missing[@]}" -gt 0 ]; then
  if [ "$(id -u)" -eq 0 ]; then
    (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${missing[@]}") >/dev/null
  else
    echo "the tests need Debian's ${missing[*]}: sudo apt-get install ${missing[*]}" >&2
    exit 1
  fi
fi
.venv/bin/ruff check .
.venv/bin/ruff format --check .
.venv/bin/mypy

if [ -z "${PAMLAB_TEST_POSTGRES_URL:-}" ]; then
  pgdir=$(mktemp -d /tmp/pamlab-pg.XXXXXX)
  eval "$(bash scripts/postgres.sh start "$pgdir")"
fi
export PAMLAB_TEST_POSTGRES_URL
wait "$compiling"
start_hogs() {
  for _ in $(seq 1 "${PAMLAB_TEST_LOAD:-0}"); do
    (while :; do :; done) &
    hogs+=("$!")
  done
  if [ "${#hogs[@]}" -gt 0 ]; then echo "running beside ${#hogs[@]} CPU hogs" >&2; fi
}
run_pytest() {
  local status
  set +e
  .venv/bin/python -m pytest -p no:cacheprovider "$@"
  status=$?
  set -e
  if [ "$status" -eq 5 ]; then
    echo "pytest collected no tests" >&2
    return 1
  fi
  return "$status"
}

if [ "$#" -gt 0 ]; then
  start_hogs
  run_pytest "$@"
  exit
fi
tier_status=0
run_pytest -m "not timing" -n "${PAMLAB_TEST_WORKERS:-2}" --durations=25 || tier_status=$?
start_hogs
run_pytest -m timing --durations=10 || tier_status=$?
exit "$tier_status"
