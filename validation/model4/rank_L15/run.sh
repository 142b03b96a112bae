#!/usr/bin/env bash
# Sensitivity of the transition to the open model choices under the model-4 defaults
# (docs/calibration.md 3.3): one sweep per variant at L = 15, H = 3, v0 in units of each
# variant's own measured c (a variant that changes the stiffness measures its own c), on
# the grid 0.05-1 c (L15_<name>.h5) and its extension to 0.02, 0.03 and 0.07 c
# (L15_<name>_low.h5), 10 realisations per point.
# Each finished file is committed; rerunning resumes.  FRAGLAB may point at a frozen install
# (the radius group needs an engine from 6254e72 on).
set -euo pipefail
cd "$(dirname "$0")"
F=${FRAGLAB:-../../../.venv/bin/fraglab}
C="--H 3 --L 15 --realisations 10 --seed 31 --jobs ${JOBS:-1} --no-progress"
VARIANTS=(
  "default"
  "mu05         material.mu=0.5"
  "gt0          material.gamma_t=0"
  "zn0          material.zeta_n=0"
  "zb01         control.zeta_b=0.1"
  "zb0          control.zeta_b=0"
  "eps2         material.tension_only=false"
  "contactgroup impact.neighbours=contact"
  "radius       impact.neighbours=radius"
  "rb05         material.rb_scale=0.5"
  "GbEb         material.nu_b=-0.5"
  "Ep05         material.E_p=0.5"
  "Ep2          material.E_p=2"
  "lcut14       sample.l_cut=1.4"
  "mused03      sample.mu_sed=0.3"
)
for grid in main low; do
  if [ $grid = main ]; then V0=0.05,0.1,0.15,0.2,0.3,0.5,0.7,1.0; suffix=""; else V0=0.02,0.03,0.07; suffix=_low; fi
  for v in "${VARIANTS[@]}"; do
    read -r name set <<< "$v"
    $F sweep $C --v0 $V0 --out "L15_${name}${suffix}.h5" ${set:+--set $set}
  done
done
