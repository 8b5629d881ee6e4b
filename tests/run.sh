#!/usr/bin/env bash
# The whole test suite from a fresh machine: system packages, the .venv, services, lint, types, tests.
# Extra arguments go to pytest (e.g. `bash tests/run.sh tests/study -x`).
set -euo pipefail
cd "$(dirname "$0")/.."
# runuser and pg_ctlcluster live in the sbin folders, which a minimal PATH lacks
export PATH="$PATH:/usr/sbin:/sbin"

as_root() { if [ "$(id -u)" = 0 ]; then "$@"; else sudo "$@"; fi; }

# System packages: Debian's Chromium drives the browser tests (Playwright cannot download a browser
# here); PostgreSQL is the second database every database test also runs against; npm installs
# axe-core, which the accessibility test injects into every page.
missing=()
[ -x /usr/bin/chromium ] || missing+=(chromium)
command -v pg_ctlcluster >/dev/null || missing+=(postgresql)
command -v npm >/dev/null || missing+=(npm)
if [ ${#missing[@]} -gt 0 ]; then
  echo "== installing system packages: ${missing[*]}"
  as_root env DEBIAN_FRONTEND=noninteractive apt-get update -qq
  as_root env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
fi

# Python 3.11.4 or a later 3.11 (the backup restore relies on tarfile's extraction filters)
python3 -c 'import sys; sys.exit(not ((3, 11, 4) <= sys.version_info[:3] < (3, 12)))' || {
  echo "ThrowLab needs Python 3.11.4 or a later 3.11; python3 is $(python3 -V 2>&1)" >&2; exit 1; }
[ -x .venv/bin/python ] || python3 -m venv .venv
.venv/bin/python -m pip install -q --disable-pip-version-check -e '.[test]'
# The browser tests' JavaScript (axe-core), exactly as the lock file pins it.
npm ci --prefix tests/browser/axe --no-audit --no-fund --silent

# PostgreSQL: start the machine's cluster and make a throwaway test database.
if command -v pg_lsclusters >/dev/null; then
  read -r pg_version pg_cluster _ < <(pg_lsclusters --no-header | head -n 1)
  as_root pg_ctlcluster "$pg_version" "$pg_cluster" start 2>/dev/null || true
  pg_port=$(pg_lsclusters --no-header | awk 'NR==1 {print $3}')
  as_root runuser -u postgres -- psql -q -p "$pg_port" -v ON_ERROR_STOP=1 <<SQL >/dev/null
DO \$\$ BEGIN
  IF NOT EXISTS (SELECT FROM pg_roles WHERE rolname = 'throwlab') THEN
    CREATE ROLE throwlab LOGIN PASSWORD 'throwlab' CREATEDB;
  END IF;
END \$\$;
SQL
  export THROWLAB_TEST_POSTGRES_URL="postgresql+psycopg://throwlab:throwlab@127.0.0.1:${pg_port}/postgres"
fi

echo "== ruff"
.venv/bin/ruff check .
echo "== mypy"
.venv/bin/mypy
echo "== pytest"
exec .venv/bin/pytest "$@"
