#!/usr/bin/env bash
# The browser tests drive Debian's chromium through Playwright (never `playwright install`):
# install it from apt when /usr/bin/chromium is missing, then check that it starts headless.
set -euo pipefail
if [ ! -x /usr/bin/chromium ]; then
    export DEBIAN_FRONTEND=noninteractive
    SUDO=""
    if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
    $SUDO apt-get update -qq
    $SUDO apt-get install -y -qq chromium
fi
/usr/bin/chromium --headless --no-sandbox --disable-gpu --version 2>/dev/null  # the Debian wrapper warns on stderr
