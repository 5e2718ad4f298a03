#!/usr/bin/env bash
# The MPI acceptance check (issue 9), run by .ci/run on an `--features mpi` build:
#   1. fpic-mpi-check under mpirun: reductions and the distributed tridiagonal sweep;
#   2. each scene below run on one rank and under `mpirun -n $RANKS`: every peak, criterion
#      value, deposited energy, history.csv entry and results.h5 cell field must agree
#      within 1e-10 relative, with the same verdict (compare.py). `fpic check --ranks`
#      says which stages run decomposed: the hydro of `decay` (z slabs), `sod` (x blocks)
#      and `default` (with strength) does; `train` (the default scene, two
#      dynamic pulses 1 s apart) keeps its state distributed
#      between the pulses, through the cooling and the quasi-static relaxation.
# Usage: tests/mpi/compare.sh [RANKS [CASE...]]   (default 2 ranks, every case; more ranks
# than cores run oversubscribed). FPIC_BLOCKS=PXxPYxPZ in the environment sets the block
# decomposition of the mpirun runs (e.g. `FPIC_BLOCKS=2x2x1 tests/mpi/compare.sh 4 default
# decay beam-thin-slab`; a case whose grid it does not fit fails).
set -euo pipefail
cd "$(dirname "$0")/../.."
RANKS="${1:-2}"
shift || true
only=("$@")
BIN=target/release/fpic
CHECK=target/release/fpic-mpi-check
MPIRUN=(mpirun --oversubscribe -n "$RANKS")
if [ "$(id -u)" -eq 0 ]; then MPIRUN=(mpirun --allow-run-as-root --oversubscribe -n "$RANKS"); fi
# one thread per rank: the ranks share the cores (results do not depend on the count)
export RAYON_NUM_THREADS=1
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT

# name | scene argument (empty: the built-in default scene) | --set overrides | the peak
# temperature (K) the one-rank run must reach (empty: none), so that a case meant to
# test the thermal path cannot pass without heating
cases=(
  "default||target.domain.cell=\"0.8 mm\"|"
  "beam-thin-slab|validation/beam-thin-slab/scene.toml|target.domain.cell=\"0.25 mm\"|"
  "thermal-pulse-train|tests/mpi/pulse-train.toml||600"
  "decay|tests/mpi/decay.toml||"
  "sod|validation/hydro-sod/scene.toml||"
  "train||target.domain.cell=\"0.8 mm\";beam.pulses.count=2;output.snapshots=[1e-7, 0.5]|"
)
# a case asked for that is not in the list is an error, not a silent skip
for want in "${only[@]}"; do
  found=0
  for c in "${cases[@]}"; do [ "${c%%|*}" = "$want" ] && found=1; done
  [ $found -eq 1 ] || { echo "compare.sh: no case \`$want\`" >&2; exit 2; }
done

"${MPIRUN[@]}" "$CHECK"

for c in "${cases[@]}"; do
  IFS='|' read -r name scene set min_t <<<"$c"
  if [ ${#only[@]} -gt 0 ] && [[ ! " ${only[*]} " == *" $name "* ]]; then continue; fi
  args=(run --quiet)
  [ -n "$scene" ] && args+=("$scene")
  # several overrides are separated by ';'
  if [ -n "$set" ]; then
    IFS=';' read -r -a sets <<<"$set"
    for x in "${sets[@]}"; do args+=(--set "$x"); done
  fi
  t0=$(date +%s%N)
  "$BIN" "${args[@]}" --out "$work/$name-1" >"$work/$name-1.log" 2>&1 || { cat "$work/$name-1.log"; exit 1; }
  t1=$(date +%s%N)
  "${MPIRUN[@]}" "$BIN" "${args[@]}" --out "$work/$name-$RANKS" >"$work/$name-$RANKS.log" 2>&1 || { cat "$work/$name-$RANKS.log"; exit 1; }
  t2=$(date +%s%N)
  python3 tests/mpi/compare.py "$name" "$work/$name-1" "$work/$name-$RANKS" "$RANKS" $(((t1 - t0) / 1000000)) $(((t2 - t1) / 1000000)) $min_t
done
