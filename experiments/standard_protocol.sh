#!/usr/bin/env bash
# The standard-protocol table: every reference row on the same 420 test-v1 episodes (500 steps, 1 m, 3-8 rooms).
# Usage: bash experiments/standard_protocol.sh [ROW ...]   (rows: shipped controller pose-controller oracle random, or
# a run or checkpoint folder, evaluated into runs/protocol/<its name>; default the five reference rows)
# Each row evaluates into runs/protocol/<row>/ (skipped when its results.json exists), then the table is printed by
# experiments/standard_table.py. Rendering does not change what random, the oracle or the true-pose controller do,
# so they render with geom_detail=low; a checkpoint sees what it trained on.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
rows=("$@")
[ ${#rows[@]} -eq 0 ] && rows=(shipped controller pose-controller oracle random)
for row in "${rows[@]}"; do
  out=runs/protocol/$(basename "$row")
  [ -f "$out/results.json" ] && continue
  rm -rf "$out"
  case $row in
    shipped) $PY -m pipeline.cli eval --checkpoint models/imagenav --out "$out" --quiet ;;
    controller) $PY -m pipeline.cli eval --checkpoint models/imagenav_relpose --out "$out" --quiet ;;
    pose-controller|oracle|random) $PY -m pipeline.cli eval --policy "$row" --out "$out" --quiet geom_detail=low ;;
    *) $PY -m pipeline.cli eval --checkpoint "$row" --out "$out" --quiet ;;
  esac
done
$PY experiments/standard_table.py runs/protocol
