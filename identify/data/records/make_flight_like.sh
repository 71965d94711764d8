#!/usr/bin/env bash
# Regenerate the flight-like records (see identify/data/README.md, "Flight-like records") with the
# independent NumPy/SciPy model (tests/reference/make_independent_record.py; no flexjax or
# identify): steady state, DOP853 rtol 1e-10, 80 s, white noise; truths flight_a and far.
set -euo pipefail
cd "$(dirname "$0")/../.."
gen=(python tests/reference/make_independent_record.py)
out=identify/data/records
flight=(--truth flight_a --theta 0 --fs 800 --duration 80 --noise-urad 0.3 --seed 11)
"${gen[@]}" "${flight[@]}" --out "$out/flight_theta0_800hz.csv"
"${gen[@]}" "${flight[@]}" --line 0.83,0.5,roll --out "$out/flight_theta0_800hz_line.csv"
"${gen[@]}" --truth flight_a --theta 45 --fs 100 --duration 80 --noise-urad 0.05 --seed 12 \
    --sensor raw-ads --out "$out/flight_theta45_rawads.csv"
"${gen[@]}" --truth far --theta 90 --fs 100 --duration 80 --noise-urad 0.02 --seed 13 \
    --out "$out/far_theta90_100hz.csv"
