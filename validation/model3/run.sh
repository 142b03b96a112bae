#!/usr/bin/env bash
# The default material of model 3 (docs/calibration.md 4): the <M2/M1>(v0) curve at
# L = 30, H = 3 with c measured for the material, and the issue's acceptance sweep.
# Resumable: rerun to finish an interrupted sweep. FRAGLAB may point at a frozen install.
set -euo pipefail
cd "$(dirname "$0")"
F=${FRAGLAB:-../../.venv/bin/fraglab}
J="--jobs ${JOBS:-2} --no-progress"
# 1. the curve: 10 velocities, 10 realisations each
$F sweep --H 3 --L 30 --v0 0.05,0.1,0.15,0.2,0.25,0.3,0.4,0.5,0.7,1.0 --realisations 10 --seed 41 $J \
   --out curve_H3.h5
# 2. the acceptance check of issue 7: every realisation relaxed
$F sweep --H 3 --v0 0.1 0.2 0.3 --realisations 3 --L 30 $J --out accept_H3.h5
# 3. sensitivity of the model-3 transition to the beam dashpots of the dynamic phase
$F sweep --H 3 --L 30 --v0 0.1,0.15,0.2,0.3,0.5 --realisations 10 --seed 41 $J --out L30_zb0.h5 \
   --set control.zeta_b=0
# 4. the relaxed fraction at H = 15 under model 3's caps
$F sweep --H 15 --L 30 --v0 0.01,0.1,0.3,0.5,1.0 --realisations 2 --seed 101 $J --out relaxed_H15.h5
