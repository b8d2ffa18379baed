#!/usr/bin/env bash
# The suite against the newest versions that pyproject.toml allows (not constraints.txt).
#
# Run it before landing anything that touches a solver interface or a dependency, and
# whenever constraints.txt changes. It makes a fresh venv outside the clone, installs the
# project with the test and docs extras unconstrained, prints the resolved versions, runs the
# README's test command and the strict docs build.
#
#   scripts/check_latest.sh                 the check
#   scripts/check_latest.sh --freeze FILE   also write the resolved set to FILE (a new
#                                           constraints.txt once the check has passed)
#   PYTEST_ARGS='-x tests/test_x.py' scripts/check_latest.sh   a part of the suite
set -euo pipefail
cd "$(dirname "$0")/.."
freeze=""
if [ "${1:-}" = "--freeze" ]; then
  freeze="${2:?--freeze needs a file}"
fi
venv="$(mktemp -d)/venv-latest"
trap 'rm -rf "$(dirname "$venv")"' EXIT
export MPLBACKEND=Agg
python3 -m venv "$venv"
"$venv/bin/pip" install --quiet --upgrade pip
"$venv/bin/pip" install --quiet --upgrade -e '.[test,docs]'
echo "== resolved (newest allowed):"
"$venv/bin/nlp-isac" --version || true
"$venv/bin/pip" freeze --exclude-editable | grep -iE '^(casadi|clarabel|cvxpy|h5py|numpy|scipy|scs|matplotlib)=='
# shellcheck disable=SC2086
"$venv/bin/python" -m pytest -q ${PYTEST_ARGS:-}
"$venv/bin/mkdocs" build --strict --quiet --site-dir "$(dirname "$venv")/site"
if [ -n "$freeze" ]; then
  {
    echo "# The tested set: the exact versions CI, the README's numbers and the data files were made with."
    echo "# Install with: pip install -c constraints.txt -e '.[test]'   (the newest allowed: scripts/check_latest.sh)"
    echo "# Regenerate after a deliberate upgrade: scripts/check_latest.sh --freeze constraints.txt"
    "$venv/bin/pip" freeze --exclude-editable | grep -v '^pip==' | sort -f
  } > "$freeze"
  echo "== wrote $freeze"
fi
