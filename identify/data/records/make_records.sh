#!/usr/bin/env bash
# Regenerate the bundled synthetic records (see identify/data/README.md): steady state, 80 s at
# 100 Hz, 0.02 microrad white noise, sensor "corrected"; Table 5 truth at -90, 0, 45,
# 90 deg and the nominal Table 2 model at 0 deg.
set -euo pipefail
cd "$(dirname "$0")"
common=(--duration 80 --fs 100 --noise-urad 0.02 --sensor corrected)
identify synth --theta 0 --params table5 --seed 1 "${common[@]}" --out goes8_theta0_table5.csv
identify synth --theta -90 --params table5 --seed 2 "${common[@]}" --out goes8_theta-90_table5.csv
identify synth --theta 45 --params table5 --seed 3 "${common[@]}" --out goes8_theta45_table5.csv
identify synth --theta 90 --params table5 --seed 4 "${common[@]}" --out goes8_theta90_table5.csv
identify synth --theta 0 --params nominal --seed 5 "${common[@]}" --out goes8_theta0_nominal.csv
