#!/usr/bin/env bash
# Validation campaign (docs/validation.md), H = 7, L = 30, model 6, the material's measured c.
#   H7.h5        seed 41: the coarse pass (5 realisations at 0.05-1 c) that locates the maximum
#                of <M2/M1>; the refined grid (10 a point) is run into the same file once the
#                coarse pass is in (its velocities contain the coarse ones: nothing is recomputed)
# Resumable: rerun to finish an interrupted sweep. FRAGLAB may point at a frozen install.
set -euo pipefail
cd "$(dirname "$0")"
F=${FRAGLAB:-../../.venv/bin/fraglab}
J="--H 7 --L 30 --jobs ${JOBS:-2} --no-progress"
# coarse pass (skipped once the file exists: the refined grid below contains it, and the sweep
# refuses a file that holds realisations beyond its own grid)
[ -e H7.h5 ] || $F sweep $J --v0 0.05,0.1,0.15,0.2,0.3,0.4,0.5,0.7,1.0 --realisations 5 --seed 41 --out H7.h5
# refined grid: the coarse pass puts the maximum between 0.3 and 0.7 c (697 +- 220 m_p at 0.4,
# 639 +- 94 at 0.7; v_c = 0.39 +- 0.19 c): 4 below, 0.25-0.6 around it, 0.7, 0.85, 1
$F sweep $J --v0 0.05,0.1,0.15,0.2,0.25,0.3,0.35,0.4,0.45,0.5,0.6,0.7,0.85,1.0 --realisations 10 --seed 41 --out H7.h5
# focus: the refined grid puts the maximum at 0.419 +- 0.047 c (953 +- 170 m_p at 0.4 c): the five
# velocities within about +-30 % of it (0.3-0.5 c, 0.5 c among them) and 0.6 c get 10 more (seed 42)
$F sweep $J --v0 0.3,0.35,0.4,0.45,0.5,0.6 --realisations 10 --seed 42 --out H7_focus.h5
