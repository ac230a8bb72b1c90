# Shared by the bench/gpu_*.sh suites (source it): folders, and `step NAME LIMIT_S COMMAND...`,
# which runs one step under its own time limit, logs its wall time and packs everything into
# $OUT/suite.tgz after it, so a device call cut off at its limit still returns what finished.
# ONLY="name1 name2" runs just those steps (a short call when machines are being taken back).
OUT=${OUT:-out/gpu_suite}
WORK=${WORK:-/tmp/gpu_suite}
mkdir -p "$OUT" "$WORK/bench"
export PYTHONUNBUFFERED=1
now() { date +%s.%N; }
step() {
  local name=$1 limit=$2 t; shift 2
  if [ -n "${ONLY:-}" ] && [[ " $ONLY " != *" $name "* ]]; then return 0; fi
  t=$(now)
  timeout "$limit" "$@" > "$WORK/$name.log" 2>&1
  echo "$name rc=$? wall_s=$(awk "BEGIN{print $(now) - $t}")" | tee -a "$WORK/steps.log"
  tar czf "$OUT/suite.tgz" -C "$WORK" .
}
nvidia-smi --query-gpu=name,memory.total --format=csv > "$WORK/gpu.txt" 2>&1
