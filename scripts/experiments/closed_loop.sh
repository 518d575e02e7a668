#!/usr/bin/env bash
# The sim-to-real loop on the reference robot, end to end: deploy, record, fit, randomise, retrain,
# measure. The reference robot (docs/REFERENCE_ROBOT.md) plays the lab's robots, its hidden parameters
# drawn from SEED; nothing downstream of the bag sees them.
#
#   scripts/experiments/closed_loop.sh OUT_DIR
#
#   1 deploy    isli export: the source prober as the NumPy policy the node serves
#   2 record    isli hil --backend reference: one episode of HIL_STEPS control steps at HIL_SPEED, the
#               served prober (isli serve, its own process, loopback DDS) against the reference robots,
#               motion capture with the noise and dropouts of MOCAP; OUT_DIR/hil/bag (PoseArray, Twist)
#   3 fit       isli fit on that bag: the wheels model's motor gain and the loop's latency, from the
#               prober's own drive (the swarm's robots ran their flocking on board: their commands are not
#               in the bag, so the fit uses the prober alone; its gentle drive never reaches the floor's
#               traction limit, so floor friction is left out: scripts/experiments/sysid_reference.py
#               fits it from a dedicated drive); OUT_DIR/fit.json
#   4 retrain   isli train --fitted: a fine-tune of the source on the wheels robot randomised around the
#               fit (evaluation/fitted.py); OUT_DIR/finetune
#   5 measure   isli eval --backend reference: the fine-tune on EPISODES episodes (from seed 0) of the lab's
#               robots under the deployed loop (isli gap's `deployed` column); OUT_DIR/eval. The same
#               command with --checkpoint SOURCE plays the same episodes, so the two pair (McNemar):
#               scripts/results/closed_loop_table.py
#
# Defaults are the small scale a 2-core CPU runs (docs/REFERENCE_ROBOT.md, "The closed loop", for its
# times); the GPU scale of step 4 is TRAIN_ARGS="--preset fast" TRAIN_STEPS=60000000 with --max-minutes.
set -euo pipefail
OUT=${1:?usage: scripts/experiments/closed_loop.sh OUT_DIR}
SOURCE=${SOURCE:-models/mjx-wheels-n6}  # the prober deployed, an MJX wheels checkpoint
SEED=${SEED:-3}  # reference.hidden_seed: the lab's robots
HIL_STEPS=${HIL_STEPS:-600}  # control steps of the recorded episode (30 s at ctrl_dt 0.05 s)
HIL_SPEED=${HIL_SPEED:-0.5}  # times real time: the reference robot's 7 worlds step in about 12 ms a control
# step on a free core, but a busy 2-core CPU fell behind a 50 ms period at real time (measured: 90 ms)
MOCAP=${MOCAP:-"--set loop.position_noise=0.002 --set loop.dropout=0.01"}  # m, probability: OptiTrack-like
FIT_ARGS=${FIT_ARGS:-"--popsize 4 --maxiter 6"}
TRAIN_STEPS=${TRAIN_STEPS:-32768}
TRAIN_ARGS=${TRAIN_ARGS:-"--preset fast --ppo num_envs=16 --ppo num_minibatches=4 --ppo lr_warmup_updates=32
  --ppo lr_start=3e-5"}  # 16 envs of the source's 4,096: its rate scaled by the square root of the ratio
EPISODES=${EPISODES:-200}
ISLI=${ISLI:-isli}
LAB=(--set "reference.hidden_seed=$SEED")
DEPLOYED=(--set loop.control_period=2 --set loop.obs_latency=1 --set loop.act_latency=1  # isli gap's
  --set loop.position_noise=0.01 --set loop.dropout=0.05 --set loop.speed_spread=0.1  # `deployed` column
  --set loop.gain_spread=0.1)

mkdir -p "$OUT"
set -x
$ISLI export --checkpoint "$SOURCE" --out "$OUT/policy.npz"
# shellcheck disable=SC2086  # MOCAP, FIT_ARGS and TRAIN_ARGS are lists of flags
$ISLI hil --export "$OUT/policy.npz" --backend reference "${LAB[@]}" $MOCAP --steps "$HIL_STEPS" \
    --speed "$HIL_SPEED" --out "$OUT/hil"
# shellcheck disable=SC2086
$ISLI fit --log "$OUT/hil/bag" --params motor_gain,latency --set mjx.robot=wheels \
    --set mjx.wheels.windup_margin=10 $FIT_ARGS --out "$OUT/fit.json"
# shellcheck disable=SC2086
$ISLI train --backend mjx --fitted "$OUT/fit.json" --init "$SOURCE" --n 6 --steps "$TRAIN_STEPS" $TRAIN_ARGS \
    --no-progress --out "$OUT/finetune"
$ISLI eval --backend reference "${LAB[@]}" "${DEPLOYED[@]}" --checkpoint "$OUT/finetune" --episodes "$EPISODES" \
    --seed 0 --no-progress --out "$OUT/eval"
