#!/usr/bin/env bash
# Model 5 (docs/calibration.md 4): the <M2/M1>(v0) curve at L = 30, H = 3 (sweep seed 41,
# 10 realisations per point; the velocities 0.1, 0.15, 0.2, 0.3 and 0.5 c are those of
# validation/model4/confirm_L30/L30_sources.h5, the same realisations bit for bit, so this
# file holds the other five), the issue's acceptance sweep, the lowest velocities at H = 3,
# and the relaxed fraction at H = 15.
# Resumable: rerun to finish an interrupted sweep. FRAGLAB may point at a frozen install.
set -euo pipefail
cd "$(dirname "$0")"
F=${FRAGLAB:-../../.venv/bin/fraglab}
J="--jobs ${JOBS:-2} --no-progress"
$F sweep --H 3 --L 30 --v0 0.05,0.25,0.4,0.7,1.0 --realisations 10 --seed 41 $J --out curve_H3.h5
$F sweep --H 15 --L 30 --v0 0.01,0.1,0.3,0.5,1.0 --realisations 4 --seed 101 $J --out relaxed_H15.h5
$F sweep --H 3 --v0 0.1 0.2 0.3 --realisations 3 --L 30 $J --out accept_H3.h5
$F sweep --H 3 --L 30 --v0 0.01,0.02,0.03 --realisations 10 --seed 41 $J --out low_H3.h5
# the shortest Delaunay cutoff, l_cut = 1.4 (the top v_c-lowering variant at L = 15, calibration.md 3.3),
# on the model-5 material at L = 30, paired seed by seed with the curve (l_cut leaves the packing alone)
$F sweep --H 3 --L 30 --v0 0.1,0.15,0.2,0.3,0.5 --realisations 10 --seed 41 $J --out L30_lcut14.h5 --set sample.l_cut=1.4
