#!/usr/bin/env bash
# The whole `identify fit --theta 0` as a process, cold compilation cache, for a baseline
# commit and for this tree, one after the other on the same machine (issue 11: the fit may
# not take longer than before). Usage: bash benchmarks/fit_compare.sh [BASE_COMMIT]
# (default afabec3, the tree before the global stage and the line loss). Needs the
# project's .venv.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
base_commit=${1:-afabec3}
base=$(mktemp -d)/base
git -C "$root" worktree add -q "$base" "$base_commit"
trap 'git -C "$root" worktree remove --force "$base"' EXIT
for tree in "$base" "$root"; do
  cache=$(mktemp -d); out=$(mktemp -d)
  start=$(date +%s.%N)
  (cd "$tree" && PYTHONPATH="$tree" FLEXJAX_CACHE_DIR="$cache" "$root/.venv/bin/python" -c \
    "import sys; from identify.cli import main; sys.exit(main())" \
    fit --theta 0 --out "$out/fit" --no-plots > "$out/log" 2>&1)
  end=$(date +%s.%N)
  echo "$(git -C "$tree" rev-parse --short HEAD) wall $(echo "$end - $start" | bc) s: $(grep 'data misfit' "$out/log")"
done
