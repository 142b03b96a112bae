#!/usr/bin/env bash
# Debian tools the tests call: h5dump (hdf5-tools).
set -euo pipefail
if command -v h5dump >/dev/null 2>&1; then exit 0; fi
SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
$SUDO apt-get update -q
DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -q hdf5-tools
