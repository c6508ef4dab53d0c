#!/usr/bin/env bash
# Sets up pamlab and its test tools, starts a throwaway PostgreSQL (unless PAMLAB_TEST_POSTGRES_URL is
# given), then runs the linters and the whole test suite against SQLite and PostgreSQL.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
if ! command -v chromium >/dev/null; then
  if [ "$(id -u)" -eq 0 ]; then
    (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium) >/dev/null
  else
    echo "the panel tests need Debian's chromium: sudo apt-get install chromium" >&2
    exit 1
  fi
fi
.venv/bin/ruff check .
.venv/bin/ruff format --check .
.venv/bin/mypy

pgdir=""
if [ -z "${PAMLAB_TEST_POSTGRES_URL:-}" ]; then
  pgdir=$(mktemp -d /tmp/pamlab-pg.XXXXXX)
  eval "$(bash scripts/postgres.sh start "$pgdir")"
  trap 'bash scripts/postgres.sh stop "$pgdir"; rm -rf "$pgdir"' EXIT
fi
export PAMLAB_TEST_POSTGRES_URL

set +e
.venv/bin/python -m pytest -p no:cacheprovider "$@"
status=$?
set -e
if [ "$status" -eq 5 ]; then
  echo "pytest collected no tests" >&2
  exit 1
fi
exit "$status"
