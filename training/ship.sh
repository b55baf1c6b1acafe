#!/usr/bin/env bash
# The exact commands that produce the shipped checkpoints in checkpoints/<plant>/<model>/.
#
# Preset "quick" (training/presets.py): training.collect's quick data (4000 random-action
# trajectories x 25 steps, collect seed 0), N_p = 20, Adam lr 1e-3, batch 1000, 20 batches
# an epoch; training stops by early-stopping patience on the held-out 25-step state error
# (15 epochs without a better one; the 500-epoch cap is a generous maximum, and meta.json's
# stopped_early says which ended the run, train_seconds how long it took); model seed 0.
# Two jobs at a time, one torch thread each. Measured on the shared 2-core machine under the
# old fixed 60-epoch rule: all nine trained in 19 min, the nine fit-error runs in 2.5 min;
# each checkpoint's train_seconds gives its time under the patience rule (README).
# Then `wncs fit-error` (1e5 samples, beta <= 30, seed 0) on each, and the resume state
# (optimiser, RNG) is deleted: it is not shipped. fit-error's defaults are the shipped rule:
# x_last half in the initial-state box, half out to the divergence bound with a log-uniform
# scale in [1e-4, 1] (--box-share 0.5 --scale-min 1e-4), relative weighting, degree 1-3
# fitted monotone in ||x|| and beta by constrained least squares (cvxpy, Clarabel), sampled under the
# loop's default controller settings (--clip range --decode network, recorded in error_model.json as
# controller_settings; the files fitted before that option clipped to the monotone branch).
# The monotone refit of the nine (step 2 alone, same command) took about 10 min on the
# shared 2-core machine, two jobs at a time.
#
# Usage: training/ship.sh            (from anywhere, venv active; logs in ${LOG_DIR:-/tmp/wncs_ship_logs};
#        OUT_ROOT=DIR training/ship.sh writes DIR/<plant>/<model>/ instead of checkpoints/)
set -euo pipefail
cd "$(dirname "$0")/.."
LOG_DIR=${LOG_DIR:-/tmp/wncs_ship_logs}
OUT_ROOT=${OUT_ROOT:-checkpoints}
JOBS=${JOBS:-2}
mkdir -p "$LOG_DIR"
export LOG_DIR OUT_ROOT

PLANTS="double_pendulum_tanh double_pendulum_cubic cartpole"
MODELS="proposed dkac dkuc"

jobs_list() { for p in $PLANTS; do for m in $MODELS; do echo "$p $m"; done; done; }

# 1. train (each: wncs train --plant P --model M --preset quick --seed 0 --out checkpoints/P
#    --device cpu --threads 1; one process per pair, JOBS at a time: training/train_all.py).
# A run that was interrupted (its resume.pt exists) continues where it stopped (--resume
# gives exactly the uninterrupted result). --threads 1 --device cpu: the CPU result bits
# depend on the thread count, and these are the settings the shipped checkpoints used.
python -m wncs_apps.training.train_all --preset quick --seed 0 --out "$OUT_ROOT" --jobs "$JOBS" \
  --device cpu --threads 1 --plants "${PLANTS// /,}" --models "${MODELS// /,}" --log-dir "$LOG_DIR"

# 2. prediction-error model (each: wncs fit-error --checkpoint checkpoints/P/M --samples 100000 --max-beta 30 --seed 0;
#    the defaults --box-share 0.5 --scale-min 1e-4 --weighting relative are the shipped sampling and fit)
jobs_list | xargs -P "$JOBS" -L 1 sh -c '
  wncs fit-error --checkpoint "$OUT_ROOT/$0/$1" --samples 100000 --max-beta 30 --seed 0 \
    --threads 1 --no-progress > "$LOG_DIR/fit_error_$0_$1.log" 2>&1 \
  && echo "fitted $0/$1" || { echo "FAILED fit-error $0/$1 (see $LOG_DIR/fit_error_$0_$1.log)"; exit 255; }'

# 3. the resume state is not shipped
rm -f "$OUT_ROOT"/*/*/resume.pt
