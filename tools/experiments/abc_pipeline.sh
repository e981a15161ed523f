#!/usr/bin/env bash
# The learning results of docs/BENCHMARKS.md and docs/EVALUATION.md, end to end: scripted demonstrations of
# variants A-C -> dataset -> F-LAMs -> SSM-VLA, its four ablations and the ACT baseline -> offline validation ->
# closed-loop single tasks on A -> one comparison table; then a candidate to ship, trained the same way and chosen
# against vla-tiny on B at tuning seeds.
#
#   tools/experiments/abc_pipeline.sh [--root DIR] [--runs NAME,...] [--dry-run] [STAGE ...]
#   stages: collect dataset lam vla validate eval compare candidates (default: all; default root: ./experiments)
#   --runs trains, validates, evaluates and compares only these of the six runs (vla-tiny vla-act vla-no-lam
#     vla-lam1f vla-causal vla-no-depth), and the comparison states only the claims between them: a rerun of part
#     of the table in hours rather than a day. Its partners must be rerun too: runs pair only within one collection.
#   --dry-run prints each step's command (and whether it is done) without running it.
#
# Every stage is resumable and skips what is done: run the same command again after an interruption (a killed
# machine included) and it goes on. Each finished step leaves DIR/.../NAME.json (the command's --json output);
# a step without it is resumed (collect --resume, train --resume from RUN/last, eval from its chains.jsonl).
# Run it in the background, e.g.  nohup tools/experiments/abc_pipeline.sh --root /work > pipeline.log 2>&1 &
# It takes about 20 hours on 2 cores (collection 1 h, each VLA training 35-60 min, each A evaluation ~75 min).
#
# Copies of it started side by side share the work, one step each at a time: a step is taken under NAME.json.lock,
# a copy that finds it taken goes on to the next step, and waits for the taken ones before its next stage. A run's
# validation and evaluation wait for its own training only: a copy that finds the last training taken validates
# and evaluates the runs already trained first, and only then waits for that one. A training uses one core
# (THREADS=1), so two copies keep a 2-core machine busy; give each EVAL_WORKERS=1 so that their evaluations do not
# run four graphs on two cores.
#
# Settings are chosen on A-C only: variant D never appears here, and the evaluation seeds (100000..) are not
# the tuning seeds (300000.., variant B). Run it from a checkout of one commit: the six evaluations are paired
# episode by episode, which is meaningful only on one code revision (eval.json records it).
set -euo pipefail

ROOT=experiments DRY_RUN=0 ONLY=
while [[ $# -gt 0 ]]; do
  case $1 in
    --root) ROOT=$2; shift 2 ;;
    --runs) ONLY=$2; shift 2 ;;
    --dry-run) DRY_RUN=1; shift ;;
    *) break ;;
  esac
done
STAGES=("$@")
[[ ${#STAGES[@]} -eq 0 ]] && STAGES=(collect dataset lam vla validate eval compare candidates)

# The six runs of the comparison, with the names its table gives them.
ALL_VLAS=(vla-tiny vla-act vla-no-lam vla-lam1f vla-causal vla-no-depth)
declare -A LABEL=([vla-tiny]="SSM-VLA tiny" [vla-act]="ACT baseline" [vla-no-lam]="w/o LAM"
                  [vla-lam1f]="LAM one frame" [vla-causal]="causal attention" [vla-no-depth]="w/o depth")
VLAS=("${ALL_VLAS[@]}")
if [[ -n $ONLY ]]; then
  IFS=, read -ra VLAS <<< "$ONLY"
  for name in "${VLAS[@]}"; do
    [[ -n ${LABEL[$name]+set} ]] || { echo "unknown run '$name' in --runs (${ALL_VLAS[*]})" >&2; exit 2; }
  done
fi
selected() { [[ " ${VLAS[*]} " == *" $1 "* ]]; }

REPO=$(cd "$(dirname "$0")/../.." && pwd)
SSM=${SSM_VLA:-$REPO/.venv/bin/ssm-vla}
DATA=$ROOT/data RUNS=$ROOT/runs EVALS=$ROOT/evals
DS=$DATA/dsABC
# Torch threads of a training. 1 on a shared 2-core machine: contended OpenMP threads spin (40.6 samples/s with
# one thread against 3.6 with two, docs/LAM.md); 2 when the machine is otherwise idle.
THREADS=${THREADS:-1}
# Graphs of one evaluation side by side (eval --workers): the results are the same for any number.
EVAL_WORKERS=${EVAL_WORKERS:-2}
# Every task of the suite (its YAML is the one list of them), sorted as the evaluations before this script ran them.
TASKS=$("$REPO/.venv/bin/python" -c "from ssm_vla.tasks.suite import load_suite; print(','.join(sorted(load_suite().tasks)))")
[[ $DRY_RUN == 1 ]] || mkdir -p "$DATA" "$RUNS" "$EVALS" "$EVALS/tune"

log() { echo "$(date -u +%FT%TZ) $*"; }

# claim NAME.json: true when this copy is to run the step. False when its result is on disk or another copy holds
# its lock (that one is waited for before the next stage). A true claim holds the lock until run_step ends.
TAKEN=() LOCK_FD=
claim() {
  local done=$1
  if [[ -s $done ]]; then log "done already: $done"; return 1; fi
  [[ $DRY_RUN == 1 ]] && return 0
  exec {LOCK_FD}> "$done.lock"
  if ! flock -n "$LOCK_FD"; then
    exec {LOCK_FD}>&-
    log "taken by another copy: $done"
    TAKEN+=("$done")
    return 1
  fi
  if [[ -s $done ]]; then  # the other copy finished it between the two checks
    exec {LOCK_FD}>&-
    log "done already: $done"
    return 1
  fi
}

# What a dry run prints for a step: the command shell-quoted, a line to paste.
show_command() { printf "%q " "$@"; echo; }

# run_step NAME.json COMMAND...: run COMMAND of a claimed step; its --json object goes to NAME.json.
run_step() {
  local done=$1; shift
  if [[ $DRY_RUN == 1 ]]; then show_command "$@"; return; fi
  log "run: $*"
  "$@" > "$done.part"
  mv "$done.part" "$done"
  exec {LOCK_FD}>&-
  log "wrote $done"
}

step() { claim "$1" || return 0; run_step "$@"; }

# wait_for NAME.json: until the step's result is on disk (another copy may be making it); exit when it never comes.
wait_for() {
  local done=$1
  [[ $DRY_RUN == 1 || -s $done ]] && return 0
  log "waiting for another copy: $done"
  [[ -e $done.lock ]] && flock "$done.lock" true
  [[ -s $done ]] || { log "no $done: the copy that took it stopped without it, or its stage was not run"; exit 1; }
}

# The steps other copies took: the next stage may need their results.
wait_for_taken() {
  local done
  for done in "${TAKEN[@]}"; do wait_for "$done"; done
  TAKEN=()
}

# per_trained_run FUNCTION: FUNCTION NAME for each run already trained; the others' (another copy trains them) are
# deferred to run_deferred, so that a copy validates and evaluates what it can before it waits for a training.
DEFERRED=()
per_trained_run() {
  local name
  for name in "${VLAS[@]}"; do
    if [[ $DRY_RUN == 1 || -s $RUNS/$name.train.json ]]; then "$1" "$name"; else DEFERRED+=("$1 $name"); fi
  done
}

# The deferred steps, in their order, each once its run is trained: those ready first, then a wait for the next.
run_deferred() {
  local item left
  while [[ ${#DEFERRED[@]} -gt 0 ]]; do
    left=()
    for item in "${DEFERRED[@]}"; do
      if [[ -s $RUNS/${item#* }.train.json ]]; then ${item%% *} "${item#* }"; else left+=("$item"); fi
    done
    DEFERRED=("${left[@]}")
    [[ ${#DEFERRED[@]} -gt 0 ]] && wait_for "$RUNS/${DEFERRED[0]#* }.train.json"
  done
  return 0
}

stage_collect() {
  local variant seed flag
  for pair in A:0 B:1000 C:2000; do
    variant=${pair%%:*} seed=${pair##*:} flag=()
    claim "$DATA/collect$variant.json" || continue
    [[ -d $DATA/bags$variant ]] && flag=(--resume)
    run_step "$DATA/collect$variant.json" nice -n 10 "$SSM" collect --all --episodes 20 --variant "$variant" \
      --seed "$seed" --camera-size 128 --out "$DATA/bags$variant" "${flag[@]}" --json
  done
}

stage_dataset() {
  # A build that was killed leaves episode files without an index: start it again from nothing.
  claim "$DS.json" || return 0
  [[ $DRY_RUN == 1 ]] || rm -rf "$DS"
  run_step "$DS.json" nice -n 10 "$SSM" dataset build "$DATA/bagsA" "$DATA/bagsB" "$DATA/bagsC" --out "$DS" \
    --val-fraction 0.1 --json
}

# train FAMILY NAME ARGS...: a fresh run, or the rest of one from RUN/last.
train() {
  local family=$1 name=$2; shift 2
  local run=$RUNS/$name resume=()
  claim "$run.train.json" || return 0  # before anything below touches the run directory
  [[ -e $run/last ]] && resume=(--resume)
  if [[ -e $run && ! -e $run/last && $DRY_RUN == 0 ]]; then
    rm -rf "$run"   # started, but no checkpoint yet: nothing to keep, and train refuses a non-empty --out
  fi
  run_step "$run.train.json" nice -n 10 "$SSM" train "$family" --data "$DS" --out "$run" "${resume[@]}" \
    --set train.threads="$THREADS" "$@" --no-progress --json
}

stage_lam() {
  train lam lam-tiny --config tiny  # every other run's plan, and the candidate's
  if selected vla-lam1f; then train lam lam-tiny-1f --config tiny --ablation one_frame; fi
}

# train_vla NAME ARGS...: one of the comparison's runs, trained the same way as the others, unless --runs leaves it out.
train_vla() {
  local name=$1; shift
  selected "$name" || return 0
  train vla "$name" "$@" --set train.val_every=200
}

stage_vla() {
  local lam=$RUNS/lam-tiny
  train_vla vla-tiny --config tiny --lam "$lam"
  train_vla vla-act --config baseline_act
  train_vla vla-no-lam --config tiny --ablation no_lam
  train_vla vla-lam1f --config tiny --ablation lam_one_frame --lam "$RUNS/lam-tiny-1f"
  train_vla vla-causal --config tiny --ablation causal --lam "$lam"
  train_vla vla-no-depth --config tiny --ablation no_depth --lam "$lam"
}

validate_run() { step "$RUNS/$1.validate.json" nice -n 10 "$SSM" vla validate --ckpt "$RUNS/$1" --data "$DS" --json; }
stage_validate() { per_trained_run validate_run; }

# Single tasks on the seen variant A, 20 episodes of each task at seeds 100000..100199.
eval_run() {
  step "$EVALS/$1-A-single.json" nice -n 10 "$SSM" eval --checkpoint "$RUNS/$1" --variant A \
    --chain-length 1 --chains 20 --tasks "$TASKS" --workers "$EVAL_WORKERS" --out "$EVALS/$1-A-single" --json
}
stage_eval() { per_trained_run eval_run; }

# The paper's ablation ordering, as BETTER>WORSE[@TASK,...] between runs: full > one-frame LAM > no LAM, the causal
# mask below every other SSM-VLA variant, and depth helping on the three drawer tasks.
CLAIMS=("vla-tiny>vla-lam1f" "vla-lam1f>vla-no-lam" "vla-tiny>vla-causal" "vla-lam1f>vla-causal"
        "vla-no-lam>vla-causal" "vla-no-depth>vla-causal" "vla-tiny>vla-no-depth@open_drawer,close_drawer,put_block_in_drawer")
stage_compare() {
  if [[ ${#VLAS[@]} -lt 2 ]]; then log "one run: nothing to compare"; return; fi
  local name dirs=() names=() claims=() claim better worse tasks
  for name in "${VLAS[@]}"; do dirs+=("$EVALS/$name-A-single"); names+=("${LABEL[$name]}"); done
  for claim in "${CLAIMS[@]}"; do  # each between two of the runs compared, tested on the paired episodes (Holm)
    better=${claim%%>*} worse=${claim#*>} tasks=
    [[ $worse == *@* ]] && tasks=@${worse#*@} worse=${worse%%@*}
    selected "$better" && selected "$worse" && claims+=(--claim "${LABEL[$better]}>${LABEL[$worse]}$tasks")
  done
  local command=("$SSM" compare "${dirs[@]}" --figure "$EVALS/compare-A-single.png"
                 --names "$(IFS=,; echo "${names[*]}")" "${claims[@]}")
  write_comparison "$EVALS/compare-A-single.md" "${command[@]}"
}

# write_comparison OUT.md COMMAND...: run an `ssm-vla compare` into OUT.md (and stdout), one copy only.
write_comparison() {
  local out=$1; shift
  if [[ $DRY_RUN == 1 ]]; then show_command "$@"; return; fi
  exec {LOCK_FD}> "$out.lock"
  flock -n "$LOCK_FD" || { exec {LOCK_FD}>&-; log "another copy writes $out"; return; }
  "$@" | tee "$out"
  exec {LOCK_FD}>&-
  log "wrote $out"
}

# A candidate to replace vla-tiny as the policy to ship, chosen on A-C alone: trained the same way, scored on the
# validation windows and closed loop on B at tuning seeds (301000..301099, 10 episodes per task), against vla-tiny on
# the same episodes. The choice is a person's, from evals/tune/compare-candidates-B.md; nothing here reads A or D.
TUNE_SEED=301000
CANDIDATES=(vla-tiny vla-tiny-q10x)
stage_candidates() {
  train vla vla-tiny-q10x --config tiny --lam "$RUNS/lam-tiny" --set vla.action.queries=10 \
    --set vla.action.head_condition=adaln+cross --set train.val_every=200
  wait_for_taken
  step "$RUNS/vla-tiny-q10x.validate.json" nice -n 10 "$SSM" vla validate --ckpt "$RUNS/vla-tiny-q10x" --data "$DS" \
    --json
  local name dirs=()
  for name in "${CANDIDATES[@]}"; do
    step "$EVALS/tune/$name-B-single.json" nice -n 10 "$SSM" eval --checkpoint "$RUNS/$name" --variant B \
      --chain-length 1 --chains 10 --tasks "$TASKS" --seed "$TUNE_SEED" --workers "$EVAL_WORKERS" \
      --out "$EVALS/tune/$name-B-single" --json
    dirs+=("$EVALS/tune/$name-B-single")
  done
  wait_for_taken
  local command=("$SSM" compare "${dirs[@]}" --figure "$EVALS/tune/compare-candidates-B.png"
                 --names "vla-tiny,vla-tiny-q10x" --claim "vla-tiny-q10x>vla-tiny")
  write_comparison "$EVALS/tune/compare-candidates-B.md" "${command[@]}"
}

for stage in "${STAGES[@]}"; do  # all checked before any runs: a typo must not wait hours to be found
  declare -F "stage_$stage" > /dev/null || { echo "unknown stage '$stage' (collect dataset lam vla validate eval compare candidates)" >&2; exit 2; }
done
for stage in "${STAGES[@]}"; do
  # validate and eval need only each run's own training (per_trained_run): no wait before them
  if [[ $stage != validate && $stage != eval ]]; then run_deferred; wait_for_taken; fi
  log "stage $stage"
  "stage_$stage"
done
run_deferred
wait_for_taken
log "finished: ${STAGES[*]}"
