#!/usr/bin/env bash
# Validation campaign (docs/validation.md), H = 3, L = 30, model 6, the material's measured c.
# The maximum of <M2/M1> at H = 3 is known from the model-5 curve (0.23 +- 0.02 c,
# docs/calibration.md 4), which serves as this thickness's coarse pass; its five velocities
# (0.05, 0.25, 0.4, 0.7, 1 c at sweep seed 41) are in this grid, so H3.h5 pairs with
# validation/model5/curve_H3.h5 seed by seed (the model-6 check of docs/calibration.md 5).
#   H3.h5        seed 41: 4 velocities below the maximum, 5 around it (+-30 %), 5 above, 10 each
#   H3_focus.h5  seed 42: 10 more at the 5 velocities around the maximum and at 0.5 c (20 there)
# Resumable: rerun to finish an interrupted sweep. FRAGLAB may point at a frozen install.
set -euo pipefail
cd "$(dirname "$0")"
F=${FRAGLAB:-../../.venv/bin/fraglab}
J="--H 3 --L 30 --jobs ${JOBS:-2} --no-progress"
$F sweep $J --v0 0.05,0.08,0.11,0.14,0.17,0.2,0.22,0.25,0.28,0.35,0.4,0.5,0.7,1.0 --realisations 10 --seed 41 --out H3.h5
$F sweep $J --v0 0.17,0.2,0.22,0.25,0.28,0.5 --realisations 10 --seed 42 --out H3_focus.h5
