#!/usr/bin/env bash
# The test command (README, and .ci/run calls exactly this): installs what a fresh machine lacks
# (the package with its test extras, Debian's chromium for the browser tests), then runs the suite.
set -euo pipefail
cd "$(dirname "$0")"
python -m pip install --quiet --disable-pip-version-check -e '.[test]'
bash .ci/install_browser.sh && bash .ci/install_postgres.sh
python -m pytest "$@"
