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
