#!/usr/bin/env bash
# The soak campaign (issue 24): RUNS (default 20) soaks in a row of SOAK_S (default 190) s at
# 1 kHz, a parameter change every 10 s and a point call every 500 poses; every second run with
# another process keeping one core busy beside it. One summary line per run (the per-hop
# counts, PASS/FAIL) is appended to RESULTS, which should lie outside the repository.
# Usage: scripts/soak_campaign.sh RESULTS [RUNS]   (PY: the python to use, default .venv's)
set -uo pipefail
results=${1:?usage: soak_campaign.sh RESULTS [RUNS]}
runs=${2:-20}
py=${PY:-.venv/bin/python}
cd "$(dirname "$0")/.."
echo "# $(date -u +%FT%TZ) soak campaign: $runs runs of ${SOAK_S:-190} s at ${SOAK_RATE:-1000} Hz, $(nproc) cores, commit $(git rev-parse --short HEAD 2>/dev/null || echo "${SOAK_COMMIT:-unknown}")" >> "$results"
passed=0
for i in $(seq 1 "$runs"); do
  busy=""
  label="run$i/$runs-idle"
  if [ $((i % 2)) -eq 0 ]; then
    timeout 1200 python3 -c 'while True: pass' &
    busy=$!
    label="run$i/$runs-one-core-busy"
  fi
  OCEAN_CURRENT_SOAK_S=${SOAK_S:-190} OCEAN_CURRENT_SOAK_RATE=${SOAK_RATE:-1000} \
    OCEAN_CURRENT_SOAK_CHANGE_S=10 OCEAN_CURRENT_SOAK_POINT_EVERY=500 \
    OCEAN_CURRENT_SOAK_RESULTS="$results" OCEAN_CURRENT_SOAK_LABEL="$label" \
    "$py" -m pytest -q -s -p no:cacheprovider --timeout=3000 tests/ros/test_soak.py \
    > "$results.$i.log" 2>&1
  code=$?
  if [ -n "$busy" ]; then kill "$busy" 2>/dev/null; wait "$busy" 2>/dev/null; fi
  [ $code -eq 0 ] && passed=$((passed + 1))
  echo "# $(date -u +%FT%TZ) $label: pytest exit $code (log $results.$i.log)" >> "$results"
done
echo "# $(date -u +%FT%TZ) campaign done: $passed of $runs passed" >> "$results"
[ "$passed" -eq "$runs" ]
