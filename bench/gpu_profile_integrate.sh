#!/usr/bin/env bash
# One device call: where the voxel integration's time goes on the GPU (issue 7).
# First the timing study of the diagnostics and candidates at 1024 scenes, then hardware
# counters (Nsight Compute, clocks left alone) of the shipped XLA kernel and Pallas kernels,
# then (XLA_DUMP=1) XLA's optimized HLO and PTX of the shipped form. FORMS= picks the study's
# forms. Everything lands in $OUT.
# Run on the device after the wheel install line: bash bench/gpu_profile_integrate.sh
set -u
OUT=${OUT:-out/profile}
mkdir -p "$OUT"
export PYTHONUNBUFFERED=1
nvidia-smi --query-gpu=name,clocks.sm,clocks.max.sm,clocks.mem --format=csv > "$OUT/gpu.txt" 2>&1
command -v ncu >> "$OUT/gpu.txt" 2>&1
timeout 260 python bench/integrate_forms.py --batch 1024 \
  --forms ${FORMS:-diag_no_gather,diag_memory_only,pallas,pallas_masked_round_asm,pallas_yzx_storage_fast,pallas_runs_10,pallas_runs_10_w1_fast,pallas_runs_10_w1_lean,pallas_runs_25_w1_lean,pallas_runs_10_lean,pallas_runs_5_b512_lean} \
  --out "$OUT/integrate_forms_gpu_diag_1024.json" > "$OUT/forms.log" 2>&1
echo "forms rc=$?"
timeout 120 ncu --clock-control none --profile-from-start off \
  --section SpeedOfLight --section MemoryWorkloadAnalysis --section Occupancy \
  --section LaunchStats --section WarpStateStats --section SchedulerStats \
  --section ComputeWorkloadAnalysis --section InstructionStats \
  python bench/profile_integrate.py --batch 1024 --calls 1 \
  --forms shipped,${NCU_FORM:-pallas_runs_25_w1_lean} > "$OUT/ncu.txt" 2>&1
echo "ncu rc=$?"
[ -n "${XLA_DUMP:-}" ] || exit 0
XLA_FLAGS="--xla_dump_to=$OUT/xla --xla_dump_hlo_module_re=.*integrate.*" \
  timeout 60 python bench/profile_integrate.py --batch 1024 --calls 1 --forms shipped \
  > "$OUT/xla_dump.log" 2>&1
echo "xla_dump rc=$?"
