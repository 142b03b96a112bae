#!/usr/bin/env bash
# Validation campaign (docs/validation.md), H = 13, L = 30, model 6, the material's measured c.
#   H13.h5        seed 41: the coarse pass (5 realisations at 0.05-1 c) that locates the maximum
#                of <M2/M1>; the refined grid (10 a point) is run into the same file once the
#                coarse pass is in (its velocities contain the coarse ones: nothing is recomputed)
# Resumable: rerun to finish an interrupted sweep. FRAGLAB may point at a frozen install.
set -euo pipefail
cd "$(dirname "$0")"
F=${FRAGLAB:-../../.venv/bin/fraglab}
J="--H 13 --L 30 --jobs ${JOBS:-2} --no-progress"
# coarse pass (skipped once the file exists: the refined grid below contains it, and the sweep
# refuses a file that holds realisations beyond its own grid)
[ -e H13.h5 ] || $F sweep $J --v0 0.05,0.1,0.15,0.2,0.3,0.4,0.5,0.7,1.0 --realisations 5 --seed 41 --out H13.h5
