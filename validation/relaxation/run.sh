#!/usr/bin/env bash
# The relaxation study of docs/calibration.md (issue 7 part 1), one sweep after another.
# Each finished sweep file is committed; rerunning resumes unfinished ones.
# FRAGLAB may point at a frozen install of the engine (the study's code must not change under it).
set -euo pipefail
cd "$(dirname "$0")"
F=${FRAGLAB:-../../.venv/bin/fraglab}
C="--L 30 --sound-speed 1.91 --jobs ${JOBS:-1} --no-progress"
# 1. relaxed fraction over v0 = 0.01 - 1 c, H = 3
$F sweep --H 3 --v0 0.01,0.02,0.05,0.1,0.2,0.3,0.5,0.7,1.0 --realisations 3 --seed 101 $C --out relaxed_H3.h5
# 2. rule comparison, default rule, 20 realisations at 3 velocities
$F sweep --H 3 --v0 0.1,0.2,0.5 --realisations 20 --seed 202 $C --out compare_default.h5
# 3. relaxed fraction at H = 15
$F sweep --H 15 --v0 0.01,0.1,0.3,0.5,1.0 --realisations 2 --seed 101 $C --out relaxed_H15.h5
# 4. the same realisations as 2 with the dashpot-only rule, N_quiet = 3000 and 3 x the cap
$F sweep --H 3 --v0 0.1,0.2,0.5 --realisations 20 --seed 202 $C --out compare_long.h5 \
   --set control.gamma_relax=0 --set control.n_quiet=3000 --set control.t_max_crossings=60
