#!/usr/bin/env bash
# Sensitivity of the transition to the open model choices under the model-4 defaults
# (docs/calibration.md 3.3): one sweep per variant at L = 15, H = 3, v0 in units of each
# variant's own measured c (a variant that changes the stiffness measures its own c).
# Each finished file is committed; rerunning resumes.  FRAGLAB may point at a frozen install.
set -euo pipefail
cd "$(dirname "$0")"
F=${FRAGLAB:-../../../.venv/bin/fraglab}
V0=0.05,0.1,0.15,0.2,0.3,0.5,0.7,1.0
C="--H 3 --L 15 --v0 $V0 --realisations 10 --seed 31 --jobs ${JOBS:-1} --no-progress"
run() { local name=$1; shift; $F sweep $C --out "L15_${name}.h5" "$@"; }
run default
run mu05       --set material.mu=0.5
run gt0        --set material.gamma_t=0
run zn0        --set material.zeta_n=0
run zb01       --set control.zeta_b=0.1
run zb0        --set control.zeta_b=0
run eps2       --set material.tension_only=false
run contactgroup --set impact.neighbours=contact
run rb05       --set material.rb_scale=0.5
run GbEb       --set material.nu_b=-0.5
run Ep05       --set material.E_p=0.5
run Ep2        --set material.E_p=2
run lcut14     --set sample.l_cut=1.4
run mused03    --set sample.mu_sed=0.3
