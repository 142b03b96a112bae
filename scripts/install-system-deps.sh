#!/usr/bin/env bash
# Debian tools the tests call: h5dump (hdf5-tools); chromium + chromium-driver for the
# browser tests of the web pages (tests/test_web_browser.py). Idempotent: installs only
# what is missing.
set -euo pipefail
need=()
command -v h5dump >/dev/null 2>&1 || need+=(hdf5-tools)
[ -x /usr/bin/chromium ] || need+=(chromium)
[ -x /usr/bin/chromedriver ] || need+=(chromium-driver)
if [ ${#need[@]} -eq 0 ]; then exit 0; fi
SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
$SUDO apt-get update -q
DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -q --no-install-recommends "${need[@]}"
