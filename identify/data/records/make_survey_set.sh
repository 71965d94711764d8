#!/usr/bin/env bash
# The survey's full-turn synthetic set (identify/data/README.md, "Full-turn survey set"): one record
# every 30 deg of array angle from the independent NumPy/SciPy model
# (tests/reference/make_independent_record.py; no flexjax or identify), truth preset
# `fourier` (every IP1/T1 coefficient a first harmonic in the angle, f_T1 fixed), 40 s at
# 100 Hz, 0.05 microrad white noise, seed 100 + angle/30. Two records at a time (about
# 2.5 min each on one core); the truth's Fourier coefficients go to survey/truth.json.
set -euo pipefail
cd "$(dirname "$0")/../.."
out=identify/data/records/survey
mkdir -p "$out"
python - "$out/truth.json" <<'PY'
import json, os, sys, tempfile
sys.path.insert(0, "tests/reference")
from make_independent_record import FOURIER_TRUTH
doc = {
    "what": "truth of the full-turn survey set: value(theta) = mean + cos*cos(theta) + sin*sin(theta) "
    "per component (alpha [sqrt(kg)], h [sqrt(kg) m], array frame), f_T1_hz [Hz]",
    "made_by": "tests/reference/make_independent_record.py --truth fourier",
    "truth": FOURIER_TRUTH,
}
fd, tmp = tempfile.mkstemp(dir=os.path.dirname(sys.argv[1]))
with os.fdopen(fd, "w") as f:
    json.dump(doc, f, indent=1)
os.replace(tmp, sys.argv[1])
PY
seq 0 30 330 | xargs -P 2 -I{} sh -c 'python tests/reference/make_independent_record.py \
    --truth fourier --theta {} --fs 100 --duration 40 --noise-urad 0.05 \
    --seed $((100 + {} / 30)) --out '"$out"'/fourier_theta{}.csv > /dev/null'
ls "$out"
