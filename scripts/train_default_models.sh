#!/usr/bin/env bash
# Trains the shipped default models (models/infra-tiny, models/ego-tiny) end to end from
# synthesize_spd output on this CPU: data (train seed 101, validation 303, test 202, never used
# for training), samples with our LiDAR perception (build_dataset), the QA set (make_qa), the
# tokenizer (train_bpe on the prompts and the QA corpus), stage 1 and stage 2 side by side
# (they are independent), stage 3, then the models are copied into the repository and
# evaluate_planning scores them on the test split.
#
#   scripts/train_default_models.sh [--work DIR] [--models DIR] [--no-eval] [--data-only] [--recipe FILE]
#
# --recipe trains another recipe (config/recipes/*.yaml: the paper's ablation variants) instead of
# config/training/tiny.yaml; give it its own --work and --models folders.
# --data-only stops after the data and the tokenizer (to prepare them while code changes).
#
# Resumable: every step leaves a DIR/<step>.done marker and is skipped once done; a training
# stage that was interrupted continues from its checkpoint (train_dhvlm --resume), so after a
# crash or the end of a session just run the script again. DIR defaults to
# $DH_VLM_TRAIN_DIR or ~/.cache/dh_vlm/train_default (about 35 GB). Tools come from
# $DH_VLM_BIN when set (a build's devel/lib/dh_vlm), else from install/ via rosrun.
set -euo pipefail
export PATH=/usr/bin:/bin:/usr/sbin:/sbin:$PATH
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
work=${DH_VLM_TRAIN_DIR:-$HOME/.cache/dh_vlm/train_default}
models=$root/models
evaluate=1
data_only=0
recipe_arg=
while [ $# -gt 0 ]; do
  case "$1" in
    --work) work=$2; shift 2 ;;
    --models) models=$2; shift 2 ;;
    --no-eval) evaluate=0; shift ;;
    --data-only) data_only=1; shift ;;
    --recipe) recipe_arg=$(cd "$(dirname "$2")" && pwd)/$(basename "$2"); shift 2 ;;
    -h | --help) sed -n '2,19p' "${BASH_SOURCE[0]}" | sed 's/^# \{0,1\}//'; exit 0 ;;
    *) echo "train_default_models: unknown argument '$1' (try --help)" >&2; exit 2 ;;
  esac
done
mkdir -p "$work"
cd "$work"
# The tools find config/ and models/ of this checkout (common/package_paths.h).
export DH_VLM_PACKAGE_DIR=$root
recipe=${recipe_arg:-$root/config/training/tiny.yaml}

if [ -n "${DH_VLM_BIN:-}" ]; then
  run() { "$DH_VLM_BIN/$1" "${@:2}"; }
else
  [ -f "$root/install/setup.sh" ] || { echo "train_default_models: run scripts/setup.sh first" >&2; exit 1; }
  set +u
  # shellcheck disable=SC1091
  source "$root/install/setup.sh"
  set -u
  run() { rosrun dh_vlm "$@"; }
fi
start=$(date +%s)
step() { echo "[$(date +%H:%M:%S) +$(( $(date +%s) - start ))s] $*"; }
# done NAME CMD...: runs CMD unless NAME.done exists, then leaves the marker.
once() {
  local name=$1; shift
  if [ -f "$name.done" ]; then step "$name: done before, skipped"; return; fi
  step "$name ..."
  "$@"
  touch "$name.done"
}

# ------------------------------------------------------------------ data
synth() { run synthesize_spd --out "spd_$1" --sequences "$2" --frames "$3" --seed "$4" --scenario mix > "spd_$1.json" 2> "spd_$1.log"; }
once spd_train synth train 128 100 101
once spd_val synth val 4 60 303
once spd_test synth test 48 100 202
samples() { run build_dataset --root "spd_$1" --out "samples_$1" --queries perception > "samples_$1.log" 2>&1; }
qa() { run make_qa --dataset "samples_$1" --out "qa_$1.jsonl" > "qa_$1.log" 2>&1; }
for s in train val test; do once "samples_$s" samples "$s"; done
for s in train val; do once "qa_$s" qa "$s"; done

# ------------------------------------------------------------------ tokenizer
once corpus run train_dhvlm --data samples_train --qa qa_train.jsonl --write-corpus corpus.txt
once tokenizer run train_bpe --corpus corpus.txt --vocab-size 1152 --out tokenizer.json
if [ "$data_only" = 1 ]; then step "data ready in $work"; exit 0; fi

# ------------------------------------------------------------------ stages 1 and 2 (independent), then 3
train_stage() {
  local n=$1 out=$2; shift 2
  local resume=()
  [ -f "$out/checkpoint/state.json" ] && resume=(--resume)
  run train_dhvlm --stage "$n" --config "$recipe" --out "$out" "${resume[@]}" "$@" > "$out.log" 2>&1
}
if [ ! -f stage1.done ] || [ ! -f stage2.done ]; then
  pids=()
  if [ ! -f stage1.done ]; then
    step "stage 1 (log: $work/stage1.log) ..."
    (train_stage 1 stage1 --data samples_train --qa qa_train.jsonl --val-data samples_val --val-qa qa_val.jsonl \
      --tokenizer tokenizer.json && touch stage1.done) &
    pids+=($!)
  fi
  if [ ! -f stage2.done ]; then
    step "stage 2 (log: $work/stage2.log) ..."
    (train_stage 2 stage2 --data samples_train --val-data samples_val --tokenizer tokenizer.json && touch stage2.done) &
    pids+=($!)
  fi
  for p in "${pids[@]}"; do wait "$p" || { echo "train_default_models: a stage failed (see $work/stage*.log)" >&2; exit 1; }; done
fi
if [ ! -f stage3.done ]; then
  step "stage 3 (log: $work/stage3.log) ..."
  train_stage 3 stage3 --data samples_train --val-data samples_val --infra stage1/model --ego stage2/model
  touch stage3.done
fi

# ------------------------------------------------------------------ ship
step "copying the models to $models"
mkdir -p "$models"
rm -rf "$models/infra-tiny" "$models/ego-tiny"
cp -r stage3/infra "$models/infra-tiny"
cp -r stage3/ego "$models/ego-tiny"
for s in 1 2 3; do cp "stage$s/loss.png" "$models/stage${s}_loss.png"; done
du -sh "$models/infra-tiny" "$models/ego-tiny"
if [ "$evaluate" = 1 ]; then
  step "evaluate_planning on the test split ..."
  DH_VLM_MODELS_DIR=$models run evaluate_planning --dataset samples_test --split all --mode all \
    --activation-png "$work/activation_test.png" | tee evaluate_test.md
fi
step "done in $(( $(date +%s) - start )) s"
