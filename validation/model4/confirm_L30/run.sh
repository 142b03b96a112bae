#!/usr/bin/env bash
# Confirmation at L = 30 of the L = 15 ranking under model 4 (docs/calibration.md 3.5): the
# same 50 realisations (sweep seed 41 at 0.1, 0.15, 0.2, 0.3 and 0.5 c, H = 3) as
# validation/model3/curve_H3.h5 (the default material), one file per variant, so that every
# variant pairs with the default seed by seed (validation/study.py paired).
# Resumable: rerun to finish an interrupted sweep. FRAGLAB may point at a frozen install.
set -euo pipefail
cd "$(dirname "$0")"
F=${FRAGLAB:-../../../.venv/bin/fraglab}
C="--H 3 --L 30 --v0 0.1,0.15,0.2,0.3,0.5 --realisations 10 --seed 41 --jobs ${JOBS:-2} --no-progress"
run() { local name=$1; shift; $F sweep $C --out "L30_${name}.h5" "$@"; }
# the sources read literally: G_b = E_b (C08 Table I), the Hertz prefactor as C08 prints it
# (E_p/(1 - nu^2), i.e. E_p = 2 in the standard E* = E_p/(2(1 - nu^2))), no dynamic dashpots
run sources --set material.nu_b=-0.5 --set material.E_p=2 --set control.zeta_b=0
run Ep2     --set material.E_p=2
run GbEb    --set material.nu_b=-0.5
