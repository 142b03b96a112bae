#!/usr/bin/env bash
# L = 30 confirmation of the strongest levers of the L = 15 ranking (docs/calibration.md 3):
# H = 3, v0 in units of each variant's own c, 10 realisations per point.  Resumable.
set -euo pipefail
cd "$(dirname "$0")"
F=${FRAGLAB:-../../.venv/bin/fraglab}
V0=0.05,0.1,0.15,0.2,0.3,0.5,0.7,1.0
C="--H 3 --L 30 --v0 $V0 --realisations 10 --seed 31 --jobs ${JOBS:-1} --no-progress"
run() { local name=$1; shift; $F sweep $C --out "L30_${name}.h5" "$@"; }
run beamgroup  --set impact.neighbours=beam
run nodiss     --set material.zeta_n=0 --set material.gamma_t=0
run default
