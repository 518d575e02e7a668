#!/usr/bin/env bash
# The closed loop's device cells (docs/REFERENCE_ROBOT.md, "The closed loop"), one stage a device command:
#
#   scripts/gpu/gpu_closed_loop.sh OUT_DIR fit                 the system-identification drives of SEEDS
#       (default 3,0,2) on the reference robot (MuJoCo C) fitted with the wheels model (MJX on the GPU;
#       SYSID_ARGS, default --per-robot-gain, the fit script's flags):
#       OUT_DIR/sysid/sysid_reference.json; meanwhile, on the CPU cores, the lab's reference cells of
#       PROBERS (default: mjx-wheels-n6 pointmass-n6, models/ names)
#   scripts/gpu/gpu_closed_loop.sh OUT_DIR retrain FIT_JSON    a fine-tune of models/SOURCE (default
#       mjx-wheels-n6) on the wheels robot randomised around the fit (isli train --fitted) for MINUTES
#       (default 5) of the GPU, then its own-model cells beside the source's (OWN_EPISODES, default 1000, the
#       wheels robot nominal, deployed and as fitted, isli gap --fitted):
#       OUT_DIR/run_fitted.tar (the checkpoint, as scripts/results/ingest.py reads) and OUT_DIR/own_fitted/
#   scripts/gpu/gpu_closed_loop.sh OUT_DIR reference CKPT ...  the lab's reference cells of checkpoints
#       (run folders or models/ folders)
#
# The lab: the reference robot of reference.hidden_seed LAB_SEED (default 3: transport delay 1 control step,
# floor friction 0.54, motor gain 0.96, deadband 8.7 duty points) under the deployed loop (isli gap's
# `deployed` column: 10 Hz, a step of sensing and of actuation delay, 1 cm of position noise, 5% of fixes
# lost, 10% spreads of speed and gain). A reference cell is `isli eval --backend reference` of EPISODES
# (default 64) episodes from seed 0, JAX on the CPU (about 43 core-seconds an episode at N = 6), its
# summary.json and episodes.npz under OUT_DIR/reference_<name>/: every cell of one LAB_SEED plays the same
# episodes, so scripts/results/closed_loop_table.py pairs them.
# Run from the repo root with .whl carried and models/ cut to the probers named
# (scripts/gpu/device_models.sh keep ...).
set -uo pipefail
out=${1:?usage: scripts/gpu/gpu_closed_loop.sh OUT_DIR fit|retrain FIT_JSON|reference CKPT ...}
stage=${2:?usage: scripts/gpu/gpu_closed_loop.sh OUT_DIR fit|retrain FIT_JSON|reference CKPT ...}
shift 2
source scripts/gpu/device_env.sh || exit 2
mkdir -p "$out" device_runs
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader 2>/dev/null || echo "no GPU"
echo "$(nproc) cores: $(sed -n 's/^model name\s*: //p' /proc/cpuinfo | head -n 1)"
LAB=(--set "reference.hidden_seed=${LAB_SEED:-3}" --set loop.control_period=2 --set loop.obs_latency=1
     --set loop.act_latency=1 --set loop.position_noise=0.01 --set loop.dropout=0.05
     --set loop.speed_spread=0.1 --set loop.gain_spread=0.1)

reference_cell() {  # CKPT NAME: the lab's cell of one checkpoint, on the CPU
  JAX_PLATFORMS=cpu python3 -m mjx_isli.cli eval --backend reference "${LAB[@]}" --checkpoint "$1" \
    --episodes "${EPISODES:-64}" --seed 0 --no-progress --out "device_runs/reference_$2" \
    > "/tmp/reference_$2.log" 2>&1 \
    && mkdir -p "$out/reference_$2" && cp "device_runs/reference_$2/summary.json" \
      "device_runs/reference_$2/episodes.npz" "$out/reference_$2/" \
    && tail -n 2 "/tmp/reference_$2.log" || tail -n 5 "/tmp/reference_$2.log"
}

case $stage in
  fit)
    pids=()
    for prober in ${PROBERS-mjx-wheels-n6 pointmass-n6}; do  # PROBERS="": none
      reference_cell "models/$prober" "$prober" & pids+=($!)
    done
    # shellcheck disable=SC2086  # SYSID_ARGS: the script's flags, e.g. --steps 100 for a CPU try
    python3 scripts/experiments/sysid_reference.py --seeds "${SEEDS:-3,0,2}" ${SYSID_ARGS:---per-robot-gain} \
      --out "$out/sysid" \
      || echo "the fit failed" >&2
    for pid in "${pids[@]}"; do wait "$pid"; done
    ;;
  retrain)
    fit=${1:?retrain needs FIT_JSON}
    python3 -m mjx_isli.cli train --backend mjx --fitted "$fit" --init "models/${SOURCE:-mjx-wheels-n6}" --n 6 \
      --preset fast --ppo lr_warmup_updates=32 --fit-schedule --steps "${STEPS:-60000000}" \
      --max-minutes "${MINUTES:-5}" --no-progress --out /tmp/run_fitted > /tmp/train_fitted.log 2>&1 \
      || { tail -n 20 /tmp/train_fitted.log; exit 1; }
    tail -n 3 /tmp/train_fitted.log
    keep=$(mktemp -d)
    ckpt=$(ls -d /tmp/run_fitted/ckpt_* | tail -1)
    cp "$ckpt/meta.json" "$ckpt/params.msgpack" /tmp/run_fitted/metrics.jsonl "$keep/"
    # train.log, its first line the card's name: what scripts/results/ingest.py reads for the model card
    { nvidia-smi --query-gpu=name,memory.total --format=csv,noheader; cat /tmp/train_fitted.log; } \
      > "$keep/train.log"
    tar -cf "$out/run_fitted.tar" -C "$keep" .
    python3 -m mjx_isli.cli gap --backend mjx --set mjx.robot=wheels --prober "models/${SOURCE:-mjx-wheels-n6}" \
      --prober /tmp/run_fitted --conditions nominal,deployed --fitted "$fit" \
      --episodes "${OWN_EPISODES:-1000}" --seed 0 --no-progress --out device_runs/own_fitted \
      > /tmp/own_fitted.log 2>&1 && mkdir -p "$out/own_fitted" \
      && cp device_runs/own_fitted/gap.json device_runs/own_fitted/gap.npz "$out/own_fitted/" \
      || tail -n 5 /tmp/own_fitted.log
    ;;
  reference)
    pids=()
    for ckpt in "$@"; do reference_cell "$ckpt" "$(basename "$ckpt")" & pids+=($!); done
    for pid in "${pids[@]}"; do wait "$pid"; done
    ;;
  *) echo "unknown stage $stage: fit, retrain or reference" >&2; exit 2 ;;
esac
ls -lR "$out"
