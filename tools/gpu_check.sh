#!/usr/bin/env bash
# The GPU path, ready to check (issues 40 and 42). On a machine with an
# NVIDIA GPU: collect ALOHA insertion demos, train the paper-scale policies
# (Diffusion Policy's temporal U-Net and ACT; with --presets also the
# paper-vision ones, which see the `top` camera through a ResNet-18, its
# frames rendered from the demos' observations) for STEPS steps on CUDA and
# CPU_STEPS steps on the CPU (VISION_CPU_STEPS for a vision preset, whose
# step takes seconds there) from the same seed, and compare their loss
# curves over the steps both ran and their throughput. Prints one JSON object, also written to
# OUT/gpu-check.json; exits 1 where CUDA is not available or a curve
# diverges (mean relative gap over the shared steps above --tolerance).
#
# Usage (after `make cuda`, which installs the full CUDA torch wheel and
# relinks, then `cargo build --release --bins`):
#   tools/gpu_check.sh [--bin target/release/demo-score] [--out runs/gpu-check]
#                      [--steps 3000] [--cpu-steps 300] [--demos 50] [--tolerance 0.25]
#                      [--presets "paper paper-vision"] [--vision-cpu-steps 50]
set -euo pipefail
cd "$(dirname "$0")/.."
bin=target/release/demo-score out=runs/gpu-check steps=3000 cpu_steps=300 demos=50 tolerance=0.25
presets=paper vision_cpu_steps=50
while [ $# -gt 0 ]; do
  case "$1" in
    --bin) bin=$2; shift 2 ;;
    --out) out=$2; shift 2 ;;
    --steps) steps=$2; shift 2 ;;
    --cpu-steps) cpu_steps=$2; shift 2 ;;
    --demos) demos=$2; shift 2 ;;
    --tolerance) tolerance=$2; shift 2 ;;
    --presets) presets=$2; shift 2 ;;
    --vision-cpu-steps) vision_cpu_steps=$2; shift 2 ;;
    *) echo "gpu_check.sh: unknown argument $1" >&2; exit 2 ;;
  esac
done
[ -x "$bin" ] || { echo "gpu_check.sh: no binary at $bin (cargo build --release --bins)" >&2; exit 2; }
mkdir -p "$out"
[ -d "$out/demos" ] || "$bin" collect --task aloha-insertion --strategy "peg-center=$demos" --seed 0 --out "$out/demos"
for preset in $presets; do
  for policy in diffusion act; do
    for device in cuda cpu; do
      n=$steps
      if [ "$device" = cpu ]; then
        n=$cpu_steps; case "$preset" in *vision*) n=$vision_cpu_steps ;; esac
      fi
      run="$out/$policy-$preset-$device"
      rm -rf "$run"
      "$bin" train --data "$out/demos" --policy "$policy" --preset "$preset" --steps "$n" \
        --checkpoints 1 --seed 0 --device "$device" --out "$run" --loss-log "$run.csv"
    done
  done
done
python3 - "$out" "$tolerance" "$presets" <<'PY'
import csv, json, sys
out, tol, presets = sys.argv[1], float(sys.argv[2]), sys.argv[3].split()
def curve(path):
    with open(path) as f:
        return {int(r["step"]): (float(r["loss"]), float(r["steps_per_s"])) for r in csv.DictReader(f)}
report, ok = {}, True
for policy, preset in [(p, s) for s in presets for p in ("diffusion", "act")]:
    gpu = curve(f"{out}/{policy}-{preset}-cuda.csv")
    cpu = curve(f"{out}/{policy}-{preset}-cpu.csv")
    shared = sorted(set(gpu) & set(cpu))
    gaps = [abs(gpu[s][0] - cpu[s][0]) / max(abs(cpu[s][0]), 1e-12) for s in shared]
    mean_gap = sum(gaps) / len(gaps) if gaps else float("nan")
    last = max(gpu)
    report[f"{policy}-{preset}"] = {
        "shared_steps": len(shared),
        "mean_relative_loss_gap": mean_gap,
        "max_relative_loss_gap": max(gaps) if gaps else None,
        "cuda_final_step": last,
        "cuda_final_loss": gpu[last][0],
        "cuda_steps_per_s": gpu[last][1],
        "cpu_steps_per_s": cpu[max(cpu)][1],
        "speedup": gpu[last][1] / max(cpu[max(cpu)][1], 1e-12),
    }
    ok &= bool(gaps) and mean_gap <= tol
report["tolerance"] = tol
report["agree"] = ok
text = json.dumps(report, indent=2)
open(f"{out}/gpu-check.json", "w").write(text + "\n")
print(text)
sys.exit(0 if ok else 1)
PY
