#!/usr/bin/env bash
# Does LeRobot's own trainer train on a dataset demo-score wrote (e.g. curate's demos/)?
#   tools/lerobot_train_check.sh DATASET [STEPS] [POLICY]      (after `make lerobot-setup`)
# Runs `lerobot-train` (LeRobot 0.4.4) for STEPS steps (default 3) of POLICY (default
# diffusion: LeRobot's Diffusion Policy, its default U-Net, 249M parameters) on the CPU, batch
# 4, offline, into a temporary folder, and checks that it saved its last checkpoint. LeRobot's
# Diffusion Policy and ACT need an image or `observation.environment_state` among the inputs,
# so a state-only dataset (gap-reach) is refused by LeRobot, not by us; ALOHA insertion's has
# both. About a minute on 2 cores for 3 steps.
set -euo pipefail
cd "$(dirname "$0")/.."
DATA=$(realpath "$1")
STEPS=${2:-3}
POLICY=${3:-diffusion}
OUT=$(mktemp -d)
trap 'rm -rf "$OUT"' EXIT
HF_LEROBOT_HOME="$OUT/home" HF_HUB_OFFLINE=1 .venv-lerobot/bin/lerobot-train \
  --dataset.repo_id="local/$(basename "$DATA")" --dataset.root="$DATA" \
  --policy.type="$POLICY" --policy.device=cpu --policy.push_to_hub=false \
  --steps="$STEPS" --batch_size=4 --num_workers=0 --eval_freq=0 --save_freq="$STEPS" \
  --log_freq=1 --wandb.enable=false --output_dir="$OUT/train"
last=$(printf '%06d' "$STEPS")
test -f "$OUT/train/checkpoints/$last/pretrained_model/model.safetensors" \
  || { echo "lerobot-train saved no checkpoint at step $STEPS" >&2; exit 1; }
echo "lerobot-train ($POLICY) trained $STEPS steps on $DATA and saved its checkpoint"
