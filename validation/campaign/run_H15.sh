#!/usr/bin/env bash
# Validation campaign (docs/validation.md), H = 15, L = 30, model 6, the material's measured c.
#   H15.h5        seed 41: the coarse pass (5 realisations at 0.05-1 c) that locates the maximum
#                of <M2/M1>; the refined grid (10 a point) is run into the same file once the
#                coarse pass is in (its velocities contain the coarse ones: nothing is recomputed)
#   H15_focus.h5  seed 42: 10 more at the velocities around the highest <M2/M1> of the refined grid
# Resumable: rerun to finish an interrupted sweep. FRAGLAB may point at a frozen install.
set -euo pipefail
cd "$(dirname "$0")"
F=${FRAGLAB:-../../.venv/bin/fraglab}
J="--H 15 --L 30 --jobs ${JOBS:-2} --no-progress"
# coarse pass (skipped once the file exists: the refined grid below contains it, and the sweep
# refuses a file that holds realisations beyond its own grid)
[ -e H15.h5 ] || $F sweep $J --v0 0.05,0.1,0.15,0.2,0.3,0.4,0.5,0.7,1.0 --realisations 5 --seed 41 --out H15.h5
# refined grid: the coarse pass rises to a plateau of <M2/M1> from 0.5 c to the edge of its grid
# (599 +- 200 m_p at 0.5 c, 590 +- 140 at 0.7, 607 +- 250 at 1 c; m_max/M_tot still 0.6 at 1 c),
# as at H = 11: 10 a point, the grid extended to 2 c (95 realisations; the cost is in the report's
# item 7; part of its wall time was the frozen install's checkpoints, see frozen_fraglab.py)
$F sweep $J --v0 0.05,0.1,0.15,0.2,0.3,0.4,0.5,0.6,0.7,0.85,1.0,1.2,1.5,2.0 --realisations 10 --seed 41 --out H15.h5
# focus: the refined grid's <M2/M1> stands on a plateau from 0.5 to 2 c with its highest cell at
# 0.6 c (859 +- 230 m_p) and the next at 1 c (758 +- 210): 10 more at 0.4-1 c (60 realisations,
# about 1.8 core-hours)
$F sweep $J --v0 0.4,0.5,0.6,0.7,0.85,1.0 --realisations 10 --seed 42 --out H15_focus.h5
