#!/usr/bin/env bash
# The vision row (results/vision.md): one small LeRobot vision DiffusionPolicy, trained by an
# unchanged lerobot-train on camera demos exported by export-lerobot, evaluated through the
# harness's wrapper (nopg / pg / oracle) with the cameras it trained on. CPU-sized: one task
# (press the button), the agentview camera at 64 px, 20 demos, VISION_STEPS (600) training steps.
#   bash scripts/vision_row.sh [data|fit|eval|report|all]   (default all; work in build/vision)
set -euo pipefail
cd "$(dirname "$0")/.."
W=${VISION_WORK:-build/vision}
STEPS=${VISION_STEPS:-600}
STAGE=${1:-all}
source .venv/bin/activate
export HF_HUB_OFFLINE=1 WANDB_MODE=disabled
CKPT="$W/train/checkpoints/last/pretrained_model"
if [[ $STAGE == data || $STAGE == all ]]; then
  rm -rf "$W" && mkdir -p "$W"
  python -m prigo_harness demos --suite libero_goal --tasks press_the_button --episodes 20 --first-init-state 1000 \
    --out "$W/demos" --no-progress
  python -m prigo_harness export-lerobot --suite libero_goal --demos "$W/demos" --out "$W/dataset" \
    --cameras agentview --image-size 64 --repo-id local/vision_press_the_button
fi
if [[ $STAGE == fit || $STAGE == all ]]; then
  rm -rf "$W/train"
  # One thread (about 1.9 s per step here, most of it PyAV decoding the video frames of a batch): the machine's other core keeps whatever else runs.
  OMP_NUM_THREADS=1 .venv-policy/bin/lerobot-train --dataset.repo_id=local/vision_press_the_button \
    --dataset.root="$W/dataset" --dataset.video_backend=pyav --policy.type=diffusion --policy.device=cpu \
    --policy.push_to_hub=false --policy.vision_backbone=resnet18 --policy.pretrained_backbone_weights=null \
    --policy.use_group_norm=true --policy.crop_shape=[56,56] --policy.down_dims=[64,128,256] \
    --policy.n_obs_steps=2 --policy.horizon=16 --policy.n_action_steps=8 --policy.noise_scheduler_type=DDIM \
    --policy.num_inference_steps=10 --batch_size=32 --steps="$STEPS" --save_freq="$STEPS" --log_freq=50 \
    --eval_freq=0 --num_workers=0 --seed=0 --wandb.enable=false --output_dir="$W/train" 2>&1 | tee "$W/train.log"
fi
if [[ $STAGE == eval || $STAGE == all ]]; then
  python -m prigo_harness run --suites libero_goal --tasks 4 --policies "vdp=lerobot-server:$CKPT" \
    --arms nopg,pg,oracle --cameras agentview --image-size 64 --init-states 10 --workers 2 --out "$W/eval" --no-progress
fi
if [[ $STAGE == report || $STAGE == all ]]; then
  python -m prigo_harness.tools.vision_report "$W" --out results/vision
fi
