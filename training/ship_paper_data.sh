#!/usr/bin/env bash
# The exact commands that produce checkpoints/paper_data/cartpole/<model>/: the cartpole's
# three models trained on the paper's data protocol instead of the shipped near-upright data.
#
# Data: `wncs collect --preset paper` (the paper's 5000 random-action trajectories x 2000
# steps, every finite one kept, collect seed 0; ~400 MB, not shipped: this command rebuilds it,
# its sha256 is each checkpoint's data_sha256). On our cartpole (a frictionless slider with no
# rail, as the MJCF declares) such trajectories leave the upright at once: the cart drifts up to
# ~1100 m and the pole turns up to ~700 rad (unwrapped), with 8% of the steps within 12 degrees
# of upright (mod 2 pi), where the shipped data (4000 x 25 steps near upright) has all of them.
# Training: the shipped checkpoints' preset (quick: N_p = 20, 20 batches of 1000 windows an
# epoch, patience 15, at most 500 epochs: about 2.4 s an epoch here, so all three train on the
# 2-core machine in well under 2 h; two jobs at a time, one torch thread each; meta.json's
# stopped_early says whether patience or the cap ended a run, train_seconds how long it took).
# Then `wncs fit-error` as for the shipped checkpoints, and the resume state is deleted.
#
# Usage: training/ship_paper_data.sh   (venv active; DATA=FILE.npz to keep the dataset elsewhere,
#        MODELS="dkuc proposed" for some of the three, JOBS=1 for one at a time)
set -euo pipefail
cd "$(dirname "$0")/.."
LOG_DIR=${LOG_DIR:-/tmp/wncs_ship_paper_data_logs}
OUT=${OUT:-checkpoints/paper_data/cartpole}
DATA=${DATA:-/tmp/cartpole_paper_data.npz}
EPOCHS=${EPOCHS:-500}
mkdir -p "$LOG_DIR" "$OUT"
export LOG_DIR OUT DATA EPOCHS

[ -f "$DATA" ] || wncs collect --plant cartpole --preset paper --seed 0 --threads 1 --out "$DATA" --no-progress

printf '%s\n' ${MODELS:-dkuc proposed dkac} | xargs -P "${JOBS:-2}" -I{} sh -c '
  resume=""; [ -f "$OUT/{}/resume.pt" ] && resume="--resume"
  wncs train --plant cartpole --model {} --data "$DATA" --preset quick --epochs "$EPOCHS" --seed 0 \
    --out "$OUT" --device cpu --threads 1 --no-progress $resume > "$LOG_DIR/train_{}.log" 2>&1 \
  && wncs fit-error --checkpoint "$OUT/{}" --samples 100000 --max-beta 30 --seed 0 --threads 1 \
    --no-progress > "$LOG_DIR/fit_error_{}.log" 2>&1 \
  && echo "trained and fitted cartpole/{}" || { echo "FAILED cartpole/{} (see $LOG_DIR)"; exit 255; }'

for m in ${MODELS:-dkuc proposed dkac}; do rm -f "$OUT/$m/resume.pt"; done
