#!/usr/bin/env bash
# Model 4 (forced switch at the dynamic cap, docs/model.md 9.2): the relaxed fraction at
# H = 15, L = 30 over v0 = 0.01-1 c. Realisations 0 and 1 of each point have the seeds of
# validation/model3/relaxed_H15.h5 (same sweep seed), so the two models can be paired.
# Resumable: rerun to finish an interrupted sweep. FRAGLAB may point at a frozen install.
set -euo pipefail
cd "$(dirname "$0")"
F=${FRAGLAB:-../../.venv/bin/fraglab}
J="--jobs ${JOBS:-2} --no-progress"
$F sweep --H 15 --L 30 --v0 0.01,0.1,0.3,0.5,1.0 --realisations 4 --seed 101 $J --out relaxed_H15.h5
# the issue's acceptance sweep under model 4 (model 3's is validation/model3/accept_H3.h5)
$F sweep --H 3 --v0 0.1 0.2 0.3 --realisations 3 --L 30 $J --out accept_H3.h5
# the lowest velocities at H = 3 under model 4 (the model-3 curve starts at 0.05 c), same sweep seed
$F sweep --H 3 --L 30 --v0 0.01,0.02,0.03 --realisations 10 --seed 41 $J --out low_H3.h5
