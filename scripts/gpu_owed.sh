#!/usr/bin/env bash
# The GPU runs still owed by the open issues, one device command each (each fits the 600 s limit).
#   bash scripts/gpu_owed.sh STAGE      STAGE: graph | rough | rough_finish | batch | stress | longrun | bench | foot_rl | cache
# Expects `source /root/.hexwarp-gpu/env.sh` done by the caller; writes logs and JSON to $OUT.
# Run `graph` first on a fresh machine: its tests compile the flat and rough scenes (~150 s cold),
# and every later stage on the same warm machine reuses that kernel cache.
set -uo pipefail
stage=${1:?usage: gpu_owed.sh graph|rough|rough_finish|batch|stress|longrun|bench|foot_rl|cache}
out=${OUT:-/tmp/out}; mkdir -p "$out"
export PYTHONUNBUFFERED=1 PYTHONPATH=$PWD:${PYTHONPATH:-}
noise="Module .* load|NewtonWarning|warnings.warn|pipe = newton"
# a Warp kernel cache brought along (.gpu/cache, from the `cache` stage of an earlier machine) skips the cold compile
if [ -f .gpu/cache/warp-cache.tar.xz ] && [ ! -d /root/.cache/warp ]; then
  mkdir -p /root/.cache && xz -d -T0 < .gpu/cache/warp-cache.tar.xz | tar -x -C /root/.cache && echo "warp cache restored"
fi
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader | tee -a "$out/card.txt"

quiet() {  # quiet LOG TIMEOUT CMD...: run, keep the log in $out, show its tail
  local log=$1 tmo=$2; shift 2
  timeout --signal=TERM "$tmo" "$@" > "$out/$log" 2>&1; local rc=$?
  grep -v -E "$noise" "$out/$log" | tail -16; echo "[$log] rc=$rc"; return $rc
}

case "$stage" in
  graph)  # issue 6: is the whole-step graph right on rough, and what does it buy?
    quiet cuda_tests.log 300 python -m pytest -q -s -p no:cacheprovider tests/envs/test_cuda_step_graph.py \
      "tests/test_runner.py::test_resume_restores_env_and_curriculum_generators"  # the CUDA half of that test
    for cap in false true; do
      quiet "bench_capture_$cap.log" 120 python -m hexwarp.bench --task hexapod_rough hexapod_flat \
        --num_envs 1024 4096 --steps 25 --repeats 3 --train_iterations 2 --env "sim.capture_env_step=$cap" \
        --out "$out/bench_capture_$cap.json"
    done ;;
  rough)  # issue 4, part 1: the rough training run (TRAIN_TIMEOUT_S, default 570; SIGTERM saves a checkpoint)
    start=$(date +%s)
    timeout --signal=TERM "${TRAIN_TIMEOUT_S:-570}" python train.py --task hexapod_rough --num_envs 4096 \
      --max_iterations 1500 --headless > "$out/train_hexapod_rough.log" 2>&1
    echo "train wall $(( $(date +%s) - start )) s" | tee -a "$out/train_hexapod_rough.log"
    grep -v -E "$noise" "$out/train_hexapod_rough.log" | grep -E "Learning iteration|Steps per second|terrain_level|Traceback|Error" | tail -8
    run=$(ls -d logs/hexapod_rough/*/ | tail -1); last=$(cd "$run" && ls model_*.pt | sort -t_ -k2 -n | tail -1)
    tar -C "$run" -czf "$out/hexapod_rough_part1.tar.gz" params "$last" $(cd "$run" && ls events.*)
    ls -la "$run" "$out" ;;
  rough_finish)  # issue 4, part 2: resume to 1500 iterations, replay, success rate per terrain type and level
    # RESUME_TIMEOUT_S=0 skips the resume (the batch stage's, up to 1500 iterations in all), PLAY=0 the replay
    if [ "${RESUME_TIMEOUT_S:-300}" -gt 0 ]; then
      JOBS="logs/hexapod_rough:1500" BATCH_TIMEOUT_S="${RESUME_TIMEOUT_S:-300}" bash "$0" batch
    fi
    [ "${PLAY:-1}" = 1 ] && quiet play.log 120 python play.py --task hexapod_rough --num_envs 1024 --device cuda:0 --no_export
    quiet success.log 150 python -m hexwarp.experiments success-eval --methods cpg=hexapod_rough_cpg \
      "cpg_rl=hexapod_rough:-1:-1" --robots_per_cell 32 --out "$out/fig7_rough"
    tar -czf "$out/hexapod_rough_runs.tar.gz" $(for r in logs/hexapod_rough/*/; do
      echo "$r"params "$r"events.* "$r"play_summary.json; echo "$r$(cd "$r" && ls model_*.pt | sort -t_ -k2 -n | tail -1)"
      done) 2>/dev/null
    ls -la "$out" ;;
  batch)  # trainings side by side on one GPU, each to its iteration count or BATCH_TIMEOUT_S (SIGTERM saves a checkpoint)
    # JOBS="TASK_DIR:ITERATIONS[:SEED[:ENV,ENV...]] ...", TASK_DIR = LOG_ROOT/TASK (e.g. logs/h100_s1/hexapod_flat:1000:2);
    # a task dir that already holds a checkpoint is resumed up to ITERATIONS in all; new runs get --seed SEED (default
    # $SEED, else 1) and --run_name seedSEED; each ENV becomes that job's --env ENV (no commas inside a value), e.g.
    # logs/clip/hexapod_rough_foot_rl:1500:1:rewards.only_positive_rewards=true,max_base_speed=10; TRAIN_ARGS is
    # added to every train.py
    pids=(); dirs=(); tags=()
    for job in ${JOBS:?JOBS=\"LOG_ROOT/TASK:ITERATIONS[:SEED] ...\"}; do
      IFS=: read -r dir total seed envs <<< "$job"; seed=${seed:-${SEED:-1}}; task=$(basename "$dir"); root=$(dirname "$dir")
      tag=$(basename "$root")_$task  # log and pack names: the same task may run under two roots (seeds)
      dirs+=("$dir"); tags+=("$tag")  # every job is packed below, a finished one too
      args=(--max_iterations "$total" --seed "$seed" --run_name "seed$seed")
      read -r ckpt last_it <<< "$(python -c "import train; from hexwarp.checkpoints import checkpoint_iteration
p = train.find_checkpoint('$dir', '-1', -1); print(p, checkpoint_iteration(p))" 2>/dev/null)"
      if [ -n "$ckpt" ]; then  # the newest checkpoint and its iteration (hexwarp.checkpoints reads the name)
        left=$(( total - 1 - last_it ))
        echo "$dir: resuming $ckpt, $left of $total iterations left"; [ "$left" -gt 0 ] || continue
        args=(--max_iterations "$left" --resume --run_name "$(basename "$(dirname "$ckpt")" | sed -E 's/^[0-9_-]+_?//')")
      fi
      for e in ${envs//,/ }; do args+=(--env "$e"); done  # this job's own overrides, on a fresh run and a resumed one
      ( start=$(date +%s)
        timeout --signal=TERM "${BATCH_TIMEOUT_S:-540}" python train.py --task "$task" --num_envs "${NUM_ENVS:-4096}" \
          --log_root "$root" --headless "${args[@]}" ${TRAIN_ARGS:-} > "$out/train_${tag}.log" 2>&1
        echo "rc=$? wall $(( $(date +%s) - start )) s" >> "$out/train_${tag}.log" ) &
      pids+=($!)
    done
    wait "${pids[@]}"
    for i in "${!dirs[@]}"; do
      dir=${dirs[$i]}; tag=${tags[$i]}; log="$out/train_${tag}.log"
      echo "== $tag"; grep -v -E "$noise" "$log" 2>/dev/null | grep -E "resumed|Learning iteration|Steps per second|terrain_level|Traceback|Error|^rc=" | tail -5
      newest=$(python -c "import train; print(train.find_checkpoint('$dir', '-1', -1))" 2>/dev/null)
      # every folder's params + events, and the newest checkpoint only (a file must stay under 16 MiB to come back)
      tar -czf "$out/runs_${tag}.tar.gz" $newest $(for r in "$dir"/*/; do
        echo "$r"params; (cd "$r" && ls events.* 2>/dev/null) | sed "s|^|$r|"; done) 2>/dev/null
    done
    ls -la "$out" ;;
  stress)  # issues 4/5: the hardest level alone on whole-episode blocks, at the training range (x1) and beyond it
    # STRESS_SCALES multiplies hexapod_rough's wave amplitude, slope angle and random height range;
    # STRESS_METHODS defaults to the plain CPG and the newest hexapod_rough checkpoint; STRESS_ARGS is added to
    # every success-eval, e.g. STRESS_ARGS="--log_root logs/khz2 --env sim.dt=0.0005 --env sim.substeps=10"
    mkdir -p "$out/stress"
    for k in ${STRESS_SCALES:-1 1.5 2 2.5}; do
      read -r amp slope rnd <<< "$(python -c "from hexwarp.tasks import resolve_task; t = resolve_task('hexapod_rough').env.terrain
print(t.wave_amplitude_max * $k, t.slope_angle_max_deg * $k, max(map(abs, t.random_height_range)) * $k)")"
      quiet "stress/x$k.log" "${STRESS_TIMEOUT_S:-150}" python -m hexwarp.experiments success-eval \
        --methods ${STRESS_METHODS:-cpg=hexapod_rough_cpg cpg_rl=hexapod_rough:-1:-1} --robots_per_cell "${STRESS_ROBOTS:-32}" \
        --whole_episode_blocks --env terrain.num_levels=2 --levels 1 --env "terrain.wave_amplitude_max=$amp" \
        --env "terrain.slope_angle_max_deg=$slope" --env "terrain.random_height_range=[-$rnd,$rnd]" \
        --note "hardest level alone x$k: waves $amp m, slopes $slope deg, random +-$rnd m" --out "$out/stress/x$k" \
        ${STRESS_ARGS:-}
      # pack each scale as it ends: a command cut short keeps the scales done, and few loose files come back
      (cd "$out" && tar -czf "stress_x$k.tar.gz" stress/x"$k".* stress/x"$k"_* && rm -f stress/x"$k".* stress/x"$k"_*)
    done
    rmdir "$out/stress" 2>/dev/null; ls "$out"/stress_x*.tar.gz ;;
  longrun)  # issue 7 item 10: 10k steps, memory flat, no kernel compiled after warm-up
    quiet longrun.log 320 python -m hexwarp.longrun --task hexapod_rough --num_envs 4096 --steps 10000 \
      --out "$out/longrun.json" ;;
  bench)  # issue 6 on the card its targets name (H100): the full table (BENCH_TASKS and BENCH_ENVS narrow it)
    quiet bench.log "${BENCH_TIMEOUT_S:-420}" python -m hexwarp.bench --task ${BENCH_TASKS:-hexapod_rough hexapod_flat} --num_envs ${BENCH_ENVS:-4096 1024 16384} \
      --steps 25 --repeats 3 --train_iterations 2 --out "$out/bench.json" ;;
  foot_rl)  # issue 5 claim 1: the RL baseline on flat ground, beside the cpg_rl flat run
    bash scripts/gpu_session.sh hexapod_flat_foot_rl 1000 520 ;;
  cache)  # pack this machine's Warp kernel cache into $OUT (it comes back only under 16 MiB)
    tar -C /root/.cache -cf - warp | xz -T0 -6 > "$out/warp-cache.tar.xz"; ls -la "$out/warp-cache.tar.xz" ;;
  *) echo "unknown stage $stage (graph | rough | rough_finish | batch | stress | longrun | bench | foot_rl | cache)"; exit 2 ;;
esac
