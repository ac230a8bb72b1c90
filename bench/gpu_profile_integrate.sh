#!/usr/bin/env bash
# One device call for the voxel integration, each step under its own limit, all
# packed into $OUT/suite.tgz after every step (bench/gpu_lib.sh; ONLY="forms eval" picks steps):
#   forms    the timing study at 1024 scenes of the diagnostics and Pallas candidates (FORMS=),
#            labels checked against the shipped XLA form
#   eval     the full evaluation (all methods x 100 scenes, cold) with the library's Pallas kernel
#            (LGAS_INTEGRATE_KERNEL=pallas); compare_episodes.py then holds its episodes against
#            results/gpu_eval_2/cold (the XLA form, same command, 2026-12-14)
#   ncu      Nsight Compute counters (clocks left alone) of the shipped form and NCU_FORM
#   xla_dump XLA's optimized HLO and PTX of the shipped form (only with XLA_DUMP=1)
# Run on the device after the wheel install line: bash bench/gpu_profile_integrate.sh
set -uo pipefail
source "$(dirname "$0")/gpu_lib.sh"
nvidia-smi --query-gpu=name,clocks.sm,clocks.max.sm,clocks.mem --format=csv > "$WORK/gpu.txt" 2>&1
command -v ncu >> "$WORK/gpu.txt" 2>&1
step forms 210 python bench/integrate_forms.py --batch 1024 \
  --forms ${FORMS:-pallas_library,pallas_runs_25_w1_lean,pallas,pallas_masked_round_asm,pallas_runs_10,pallas_runs_10_w1_fast,pallas_runs_25_b256_w2_lean,pallas_yzx_storage_fast,pallas_runs_50_w1_lean,diag_memory_only} \
  --out "$WORK/bench/integrate_forms_gpu_runs_1024.json"
step eval 150 env LGAS_INTEGRATE_KERNEL=pallas LGAS_COMPILE_CACHE=/tmp/lgas_eval_cache \
  python bench/eval_phases.py --out "$WORK/bench/eval_phases_pallas.json" -- \
  --n-scenes 100 --batch-size 100 --no-progress --out "$WORK/eval_pallas"
step compare 20 python bench/compare_episodes.py results/gpu_eval_2/cold/episodes.csv \
  "$WORK/eval_pallas/episodes.csv"
step ncu 90 ncu --clock-control none --profile-from-start off \
  --section SpeedOfLight --section MemoryWorkloadAnalysis --section Occupancy \
  --section LaunchStats --section WarpStateStats --section SchedulerStats \
  --section ComputeWorkloadAnalysis --section InstructionStats \
  python bench/profile_integrate.py --batch 1024 --calls 1 \
  --forms shipped,${NCU_FORM:-pallas_library}
if [ -n "${XLA_DUMP:-}" ]; then
  step xla_dump 60 env XLA_FLAGS="--xla_dump_to=$WORK/xla --xla_dump_hlo_module_re=.*integrate.*" \
    python bench/profile_integrate.py --batch 1024 --calls 1 --forms shipped
fi
cat "$WORK/steps.log"
