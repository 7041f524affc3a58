#!/usr/bin/env bash
# The test command (README, and .ci/run calls exactly this): installs what a fresh machine lacks
# (the package with its test extras, Debian's chromium for the browser tests), then runs the suite.
set -euo pipefail
cd "$(dirname "$0")"
python -m pip install --quiet --disable-pip-version-check -e '.[test]'
bash .ci/install_browser.sh && bash .ci/install_postgres.sh
# two workers (this machine's cores; PRISM_TEST_WORKERS to change), each test file on one worker so that its
# module fixtures (generated worlds, servers, browsers) are built once
python -m pytest -n "${PRISM_TEST_WORKERS:-2}" --dist loadfile "$@"
