#!/usr/bin/env bash
# Validation campaign (docs/validation.md), H = 11, L = 30, model 6, the material's measured c.
#   H11.h5        seed 41: the coarse pass (5 realisations at 0.05-1 c) that locates the maximum
#                of <M2/M1>; the refined grid (10 a point) is run into the same file once the
#                coarse pass is in (its velocities contain the coarse ones: nothing is recomputed)
# Resumable: rerun to finish an interrupted sweep. FRAGLAB may point at a frozen install.
set -euo pipefail
cd "$(dirname "$0")"
F=${FRAGLAB:-../../.venv/bin/fraglab}
J="--H 11 --L 30 --jobs ${JOBS:-2} --no-progress"
# coarse pass (skipped once the file exists: the refined grid below contains it, and the sweep
# refuses a file that holds realisations beyond its own grid)
[ -e H11.h5 ] || $F sweep $J --v0 0.05,0.1,0.15,0.2,0.3,0.4,0.5,0.7,1.0 --realisations 5 --seed 41 --out H11.h5
# refined grid: the coarse pass has its largest <M2/M1> at the edge, 1 c (988 +- 200 m_p; 837 +- 260 at
# 0.7 c, a bump of 546 +- 140 at 0.4 c): 10 a point, the grid extended to 2 c
$F sweep $J --v0 0.05,0.1,0.15,0.2,0.3,0.4,0.5,0.6,0.7,0.85,1.0,1.2,1.5,2.0 --realisations 10 --seed 41 --out H11.h5
# focus: the refined grid puts the maximum at 1.04 +- 0.14 c (906 +- 110 m_p at 1 c, falling to 472 at
# 2 c): the velocities within about +-30 % of it (0.7-1.2 c), 1.5 c and 0.5 c get 10 more (seed 42)
$F sweep $J --v0 0.5,0.7,0.85,1.0,1.2,1.5 --realisations 10 --seed 42 --out H11_focus.h5
