#!/usr/bin/env bash
# Validation campaign (docs/validation.md), H = 5, L = 30, model 6, the material's measured c.
#   H5.h5        seed 41: the coarse pass (5 realisations at 0.05-1 c) that locates the maximum
#                of <M2/M1>, run through the service as a lab would (fraglab serve, submit,
#                fetch: the fetched file is a sweep file like any other); the refined grid (10
#                a point) is then run locally into the same file (its velocities contain the
#                coarse ones, the spec hashes are the service's: nothing is recomputed)
#   H5_focus.h5  seed 42: 10 more at the 5 velocities around the maximum and at 0.5 c (20 there)
# Resumable: rerun to finish an interrupted sweep (the service part resumes from its data
# dir, DATA, while that lives). FRAGLAB may point at a frozen install.
set -euo pipefail
cd "$(dirname "$0")"
F=${FRAGLAB:-../../.venv/bin/fraglab}
D=${DATA:-${TMPDIR:-/tmp}/fraglab-campaign-H5}
COARSE="--H 5 --L 30 --v0 0.05,0.1,0.15,0.2,0.3,0.4,0.5,0.7,1.0 --realisations 5 --seed 41"
if [ ! -e H5.h5 ]; then
  # coarse pass through the service: serve (background), submit and watch, fetch, stop
  $F serve --port 0 --workers "${JOBS:-2}" --data "$D" > "$D.serve.log" 2>&1 &
  SERVE=$!
  trap 'kill $SERVE 2>/dev/null || true' EXIT
  until [ -s "$D/server.json" ]; do sleep 2; kill -0 $SERVE || { cat "$D.serve.log"; exit 1; }; done
  ID=$($F submit --data "$D" $COARSE --json | python3 -c 'import json, sys; print(json.load(sys.stdin)["id"])')
  $F watch --data "$D" "$ID" > /dev/null 2>&1 || true
  $F status --data "$D" "$ID"
  $F fetch --data "$D" "$ID" -o H5.h5
  kill $SERVE; wait $SERVE || true
  trap - EXIT
fi
# refined grid: the coarse pass puts the maximum near 0.4-0.5 c (582 +- 250 m_p at 0.4, 562 +- 68
# at 0.5; v_c = 0.44 +- 0.12 c), broad and noisy from 0.2 c: 4 below, 0.3-0.6 around it, 0.7, 1
$F sweep --H 5 --L 30 --jobs "${JOBS:-2}" --no-progress --v0 0.05,0.1,0.15,0.2,0.25,0.3,0.35,0.4,0.45,0.5,0.6,0.7,1.0 \
  --realisations 10 --seed 41 --out H5.h5
# focus: the refined grid puts the maximum at 0.36 +- 0.065 c on a plateau 0.35-0.6 c: the five
# velocities within about +-30 % of it (0.25-0.45 c) and 0.5 c get 10 more (seed 42)
$F sweep --H 5 --L 30 --jobs "${JOBS:-2}" --no-progress --v0 0.25,0.3,0.35,0.4,0.45,0.5 \
  --realisations 10 --seed 42 --out H5_focus.h5
# focus, extended: with the focus pooled in, the plateau's highest point moves to the 0.6 c cell
# (v_c = 0.552 +- 0.092 c): 0.6 and 0.7 c get their 10 more too (the grid contains the focus's)
$F sweep --H 5 --L 30 --jobs "${JOBS:-2}" --no-progress --v0 0.25,0.3,0.35,0.4,0.45,0.5,0.6,0.7 \
  --realisations 10 --seed 42 --out H5_focus.h5
