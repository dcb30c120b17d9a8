#!/usr/bin/env bash
# The GPU measurements of docs/performance.md: bench, study and the stability matrix, all under one folder.
#
#   bash benchmarks/gpu_run.sh [OUT] [PART ...]      PART: bench, study, extremes (default: all three), issue10
#
# Each part is one glaze command (python3 -m glaze_core bench / study: the glaze CLI) with its own time
# limit (GLAZE_PART_TIMEOUT seconds, default 560) and its own log; every part writes its JSON and Markdown
# after each scene / problem / matrix cell, so a part stopped by its limit keeps what it finished. A machine
# that allows 10 minutes per command runs one part per command:
#   bash benchmarks/gpu_run.sh results bench; bash benchmarks/gpu_run.sh results study; ... extremes
# The matrix resumes: run the extremes part again after its limit and it runs only the cells not yet saved.
# The last thing printed is the short table of everything found under OUT (benchmarks/summarize.py).
set -u
cd "$(dirname "$0")/.."
OUT=${1:-results}
shift || true
PARTS=${*:-bench study extremes}
LIMIT=${GLAZE_PART_TIMEOUT:-560}
read -r -a EXTRA <<<"${GLAZE_ARGS:-}"   # e.g. GLAZE_ARGS="--quick --device cpu" for a smoke run on a CPU
mkdir -p "$OUT"
# A checkout that is not pip-installed: put the tree on the path; the built-in plugins are found through the
# entry points of glaze.egg-info (carry it, or let pip write it here without an index).
export PYTHONPATH="$PWD:$PWD/plugins${PYTHONPATH:+:$PYTHONPATH}"
if ! python3 -c "from glaze_core.plugins import default_registry as r; assert ('p2g', 'flip') in r().stages" 2>/dev/null; then
  python3 -m pip install -q --no-deps --no-build-isolation --no-index -e . >/dev/null 2>&1 || true
  python3 -c "from glaze_core.plugins import default_registry as r; assert ('p2g', 'flip') in r().stages" || {
    echo "glaze's built-in plugins are not registered: pip install -e . (or carry glaze.egg-info)"; exit 2; }
fi
python3 -c "import warp as wp; wp.init(); print('devices:', [str(d) + ' ' + d.name for d in wp.get_devices()])" 2>&1 | tail -1
if command -v nvidia-smi >/dev/null 2>&1; then   # the card, driver and clocks beside the numbers
  nvidia-smi --query-gpu=name,driver_version,memory.total,clocks.max.sm,clocks.max.mem,power.limit \
    --format=csv >"$OUT/gpu.csv" 2>&1 && cat "$OUT/gpu.csv"
fi
for part in $PARTS; do
  case $part in
    bench)    cmd=(python3 -m glaze_core bench --out "$OUT/bench") ;;
    study)    cmd=(python3 -m glaze_core study --out "$OUT/study") ;;
    extremes) cmd=(python3 -m glaze_core study --extremes --resume --out "$OUT/extremes") ;;
    issue10)  cmd=(python3 benchmarks/issue10.py --out "$OUT/issue10") ;;   # GLAZE_ARGS="--small --device cpu": smoke
    *) echo "unknown part $part (bench, study, extremes, issue10)"; exit 2 ;;
  esac
  echo "== $part: ${cmd[*]} ${EXTRA[*]} (limit ${LIMIT} s, log $OUT/$part.log)"
  start=$(date +%s)
  timeout -k 10 "$LIMIT" "${cmd[@]}" "${EXTRA[@]}" >"$OUT/$part.log" 2>&1
  rc=$?
  echo "   exit $rc after $(( $(date +%s) - start )) s"
  grep -v "^Module \|^   \|^Warp " "$OUT/$part.log" | tail -n 4
done
python3 benchmarks/summarize.py "$OUT"
