#!/usr/bin/env bash
# `mpirun -n P fpic sweep` against the serial `fpic sweep` of the same file (issue 8), run
# by .ci/run on an `--features mpi` build: sweep.csv, bisect.csv and the map must be the
# same bytes (every criterion value and verdict equal exactly), and a rerun under another
# rank count must reuse every case (resume across ranks) and write the same sweep.csv.
# Usage: tests/mpi/sweep.sh [RANKS]   (default 2; more ranks than cores run oversubscribed)
set -euo pipefail
cd "$(dirname "$0")/../.."
RANKS="${1:-2}"
BIN=target/release/fpic
MPIRUN=(mpirun --oversubscribe)
if [ "$(id -u)" -eq 0 ]; then MPIRUN=(mpirun --allow-run-as-root --oversubscribe); fi
export RAYON_NUM_THREADS=1
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
sweep=tests/mpi/sweep.toml

t0=$(date +%s%N)
"$BIN" sweep "$sweep" --out "$work/serial" >"$work/serial.log" 2>&1 || { cat "$work/serial.log"; exit 1; }
t1=$(date +%s%N)
"${MPIRUN[@]}" -n "$RANKS" "$BIN" sweep "$sweep" --out "$work/mpi" >"$work/mpi.log" 2>&1 || { cat "$work/mpi.log"; exit 1; }
t2=$(date +%s%N)
# resume under one rank more: every grid case is reused from the shared case folders
"${MPIRUN[@]}" -n "$((RANKS + 1))" "$BIN" sweep "$sweep" --out "$work/mpi" >"$work/resume.log" 2>&1 || { cat "$work/resume.log"; exit 1; }
t3=$(date +%s%N)
for f in sweep.csv bisect.csv map.png map.pdf; do
  cmp "$work/serial/$f" "$work/mpi/$f" || { echo "mpi sweep: $f differs from the serial sweep"; exit 1; }
done
python3 - "$work" "$RANKS" $(((t1 - t0) / 1000000)) $(((t2 - t1) / 1000000)) $(((t3 - t2) / 1000000)) <<'PY'
import csv, json, sys
work, ranks, ms1, msn, msr = sys.argv[1], int(sys.argv[2]), *map(int, sys.argv[3:])
rows = lambda d: list(csv.DictReader(open(f"{work}/{d}/sweep.csv")))
one, many = rows("serial"), rows("mpi")
assert len(one) == len(many) > 0, (len(one), len(many))
values = 0
for a, b in zip(one, many):
    for k, v in a.items():
        if k.endswith((".value", ".margin")) and v:
            assert float(v) == float(b[k]), (a["case"], k, v, b[k])
            values += 1
        else:
            assert v == b[k], (a["case"], k, v, b[k])
resumed = json.load(open(f"{work}/mpi/sweep.json"))
grid = len(one)
# a bisection point on another rank's grid case runs once in its own bisect folder: the
# rerun may run only those, never a grid case
assert resumed["reused"] >= grid, f"resume reused {resumed['reused']} of {grid} grid cases"
print(json.dumps({"check": "mpi-sweep", "ranks": ranks, "cases": grid, "values_equal": values,
                  "verdicts": [r["verdict"] for r in many], "serial_ms": ms1, "mpi_ms": msn,
                  "resume_ranks": ranks + 1, "resume_ms": msr, "resume_ran": resumed["ran"],
                  "resume_reused": resumed["reused"]}))
PY
