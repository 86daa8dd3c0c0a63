#!/usr/bin/env bash
# Debian's chromium for the headless browser test of `thermomap verify --serve` (tests/verification).
# Idempotent; never fails the CI run: without chromium the browser test skips with its reason.
set -u
if [ -x /usr/bin/chromium ]; then
    echo "install-chromium: /usr/bin/chromium present"
    exit 0
fi
export DEBIAN_FRONTEND=noninteractive
SUDO=""
if [ "$(id -u)" -ne 0 ] && command -v sudo >/dev/null 2>&1; then
    SUDO="sudo -n"
fi
if { $SUDO apt-get update -qq && $SUDO apt-get install -y -qq --no-install-recommends chromium; } >/tmp/install-chromium.log 2>&1; then
    echo "install-chromium: installed $(/usr/bin/chromium --version 2>/dev/null || echo chromium)"
else
    echo "install-chromium: WARNING: could not install chromium (see /tmp/install-chromium.log); the browser test will skip" >&2
fi
exit 0
