#!/usr/bin/env bash
# The README walkthrough on a fresh clone with empty caches, each step timed (the figures
# the README quotes). Usage: bash scripts/walkthrough.sh [WORKDIR]   (default: a new temp dir)
# It clones this checkout's HEAD, runs `make run` on port 8765 in the background, follows
# the walkthrough in the clone's .venv, and stops the server at the end.
set -uo pipefail
SRC=$(git -C "$(dirname "$0")" rev-parse --show-toplevel)
W=${1:-$(mktemp -d)}
export FRAGLAB_CACHE=$W/cache
git clone -q "$SRC" "$W/fraglab" && cd "$W/fraglab" || exit 1
T0=$(date +%s)
stamp() { echo "== $(( $(date +%s) - T0 )) s: $*"; }
stamp "make run"
setsid make run PORT=8765 DATA="$W/fraglab/fraglab-data" > "$W/make-run.log" 2>&1 < /dev/null &
until [ -x .venv/bin/fraglab ] && grep -q "port 8765" "$W/make-run.log" 2>/dev/null; do sleep 2; done
stamp "installed, serving"
source .venv/bin/activate
S=$(date +%s); fraglab run --L 30 --H 3 --v0 0.2 --seed 1 --no-progress; stamp "run done in $(( $(date +%s) - S )) s"
fraglab sweep --spec examples/transition_H3.toml --dry-run
S=$(date +%s); fraglab sweep --spec examples/transition_H3.toml --no-progress; stamp "sweep done in $(( $(date +%s) - S )) s"
fraglab analyze transition_H3.h5 | grep -v "^ *$" | head -9
fraglab analyze transition_H3.h5 | grep -A1 "critical velocity"
fraglab plot transition_H3.h5 --kind moments -o moments.png; stamp "figure written"
fraglab status --data "$W/fraglab/fraglab-data"
curl -s -o /dev/null -w "web page: HTTP %{http_code}\n" http://127.0.0.1:8765/
pkill -f "fraglab serve --host 127.0.0.1 --port 8765"
stamp "end ($W)"
