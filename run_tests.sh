#!/usr/bin/env bash
# The test command (README, and .ci/run calls exactly this): installs what a fresh machine lacks
# (the package with its test extras, Debian's chromium for the browser tests), then runs the suite.
set -euo pipefail
cd "$(dirname "$0")"
python -m pip install --quiet --disable-pip-version-check -e '.[test]'
if [ ! -x /usr/bin/chromium ]; then
    if [ "$(id -u)" = 0 ]; then SUDO=""; else SUDO="sudo"; fi
    $SUDO apt-get update -qq && $SUDO apt-get install -y -qq chromium >/dev/null
fi
python -m pytest "$@"
