#!/usr/bin/env bash
# tests/test_tune.py starts a throwaway PostgreSQL cluster (Debian's initdb / pg_ctl, never a running service):
# install the package from apt when /usr/lib/postgresql is missing. Debian's postinst may start its own cluster;
# the tests do not use it.
set -euo pipefail
if [ ! -d /usr/lib/postgresql ]; then
    export DEBIAN_FRONTEND=noninteractive
    SUDO=""
    if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
    $SUDO apt-get update -qq
    $SUDO apt-get install -y -qq postgresql
fi
ls /usr/lib/postgresql/*/bin/initdb >/dev/null
