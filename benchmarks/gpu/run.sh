#!/usr/bin/env bash
# The GPU benchmark runs, in phases that fit the device's 10-minute call (README, "Performance").
#   source benchmarks/gpu/setup.sh && bash benchmarks/gpu/run.sh PHASE [OUT_DIR]
# PHASE tts:    time to satisfaction, turtlebot and spacecraft, seeds 0-2 (each run's own process)
#       envs:   env throughput 1k-1M (analytic) and 1k-64k (MJX), then SAC throughput
#       cost:   the cost model (benchmarks/cost_model.py) at GPU sizes
#       cartpole: time to satisfaction of the cart-pole, seeds 0-2
#       all:    time to satisfaction of the case studies in CASES (default all three), seeds 0-2
#               vmapped in one process each (--vmap-seeds): the configs in CONFIG_DIR (default
#               experiments, the library path; experiments/paper for the paper-style runs, results
#               *_paper_gpu.json), then the cost model's COST_AXES
#               (default: updates per step) and ceilings. CACHE=warm: each case's compile cache is
#               filled by an untimed run first (--compile-cache warm; results *_warm_gpu.json)
#       variants: cart-pole training variants (of experiments/paper/cartpole.toml) (VARIANTS: ';'-separated override lists) side by side on
#               the one GPU, SEEDS (default 3) seeds vmapped each, BUDGET seconds; metrics and per-seed CSVs to OUT_DIR
#       suite:  the spec suite (benchmarks/spec_suite), seeds 0-2 vmapped per spec, JOBS specs at
#               a time on the one GPU (default 18: all at once), BUDGET seconds a run (default 400)
#       suites: several spec-suite runs at once on the one GPU, SUITES (';'-separated TAG|ONLY|OVERRIDES:
#               a results tag, a comma-separated spec list or "all", space-separated overrides), seeds
#               0-2 vmapped, all specs of all entries at once, BUDGET seconds a run (default 400);
#               spec_suite_TAG_gpu.json (+ .md) per entry
#       grid:   CONFIGS (space-separated config/spec files) x VARIANTS (';'-separated override lists,
#               "-" for none), all at once on the one GPU, SEEDS (default 3) seeds vmapped each,
#               BUDGET seconds a run (default 300); every run's metrics.csv and log tail in OUT_DIR/grid.tgz
#       sweep:  time to satisfaction of SWEEP_CASE (default spacecraft; CONFIG_DIR default
#               experiments/paper, where SAC trains) against num_envs and updates per step (SWEEP_POINTS, "num_envs:updates" pairs), seeds 0-2 vmapped
#       preset: time to satisfaction with sac.preset=cpu, then sac.preset=gpu (stt_rl.defaults.PRESETS), of
#               the paper-style configs (CONFIG_DIR, default experiments/paper, where SAC trains from
#               scratch) in CASES (default "spacecraft turtlebot"; CASES=cartpole in a call of its own),
#               seeds 0-2 vmapped, both budgets uncapped (run.total_steps=TOTAL, default 1e8: a run
#               ends at 100% or at its timeout, the phase's BUDGET (default 560 s) shared out);
#               these configs pin their [sac] keys, so the gpu side gets the table's values as
#               overrides (benchmarks/gpu/preset_compare.py --overrides gpu), the cpu side runs them
#               as pinned; time_to_satisfaction_preset_{cpu,gpu}_gpu.json, then preset_compare.py --compare
# Results go to OUT_DIR (default $OUT, else benchmarks/results/gpu) as JSON, with log.txt.
set -u
phase=${1:?phase: tts, envs, cost or cartpole}
out=${2:-${OUT:-benchmarks/results/gpu}}
mkdir -p "$out"
log="$out/log_$phase.txt"
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader >>"$log" 2>&1
common=(--override run.figures=false --override run.tensorboard=false)
# left N: N seconds, or what is left until $deadline if less (the phases that take BUDGET set it)
left() { local l=$((deadline - SECONDS)); [ "$l" -lt "$1" ] && echo "$l" || echo "$1"; }
case "$phase" in
suite)
    timeout 590 python3 -m benchmarks.spec_suite --vmap-seeds --jobs "${JOBS:-18}" --budget-s "${BUDGET:-400}" \
        --final-eval-grace-s 60 "${common[@]}" --runs-dir /tmp/spec_suite --out "$out/spec_suite_gpu.json" 2>&1 | tee -a "$log"
    ;;
suites)
    IFS=';' read -ra entries <<<"${SUITES:?SUITES: TAG|ONLY|OVERRIDES entries}"
    for e in "${entries[@]}"; do
        IFS='|' read -r tag only ovs <<<"$e"
        args=(); [ "$only" != all ] && args+=(--only "$only")
        for o in $ovs; do args+=(--override "$o"); done
        timeout "${SUITES_TIMEOUT:-590}" python3 -m benchmarks.spec_suite --vmap-seeds --jobs 18 --budget-s "${BUDGET:-400}" \
            --final-eval-grace-s "${GRACE:-40}" "${common[@]}" "${args[@]}" --runs-dir "/tmp/suite_$tag" \
            --out "$out/spec_suite_${tag}_gpu.json" >"$out/log_suite_$tag.txt" 2>&1 &
    done
    wait
    cat "$out"/log_suite_*.txt >>"$log"
    ;;
tts)
    timeout 560 python3 benchmarks/time_to_satisfaction.py \
        --configs experiments/turtlebot.toml,experiments/spacecraft.toml --seeds 0,1,2 --timeout 90 \
        "${common[@]}" --runs-dir /tmp/tts --out "$out/time_to_satisfaction_gpu.json" 2>&1 | tee -a "$log"
    ;;
cartpole)
    timeout 560 python3 benchmarks/time_to_satisfaction.py \
        --configs experiments/cartpole.toml --seeds 0,1,2 --timeout 180 \
        "${common[@]}" --runs-dir /tmp/tts --out "$out/time_to_satisfaction_cartpole_gpu.json" 2>&1 | tee -a "$log"
    ;;
envs)
    timeout 240 python3 benchmarks/env_throughput.py --backends analytic \
        --sizes 1024,4096,16384,65536,262144,1048576 --steps 200 \
        --out "$out/env_throughput_analytic_gpu.json" 2>&1 | tee -a "$log"
    timeout 240 python3 benchmarks/env_throughput.py --backends mjx --envs cartpole,spacecraft,turtlebot \
        --mjx-sizes 1024,4096,16384,65536 --mjx-steps 100 \
        --out "$out/env_throughput_mjx_gpu.json" 2>&1 | tee -a "$log"
    timeout 100 python3 benchmarks/sac_throughput.py --skip-brax \
        --out "$out/sac_throughput_gpu.json" 2>&1 | tee -a "$log"
    ;;
all)
    # BUDGET (seconds, default 480) bounds the whole phase; each step gets what is left of it.
    deadline=$((SECONDS + ${BUDGET:-480}))
    dir=${CONFIG_DIR:-experiments}; kind=$([ "$dir" = experiments ] || echo "_$(basename "$dir")")
    for case in ${CASES:-cartpole turtlebot spacecraft}; do
        want=${WANT:-80}; [ "$case" = cartpole ] && want=170
        t=$(left $want); [ "$t" -gt 20 ] || break
        # warm: the untimed run that fills the cache comes first, under the same per-run timeout
        cache=${CACHE:-cold}; sfx=$([ "$cache" = warm ] && echo _warm); n=$([ "$cache" = warm ] && echo 2 || echo 1)
        timeout $((n * t + 10)) python3 benchmarks/time_to_satisfaction.py --configs "$dir/$case.toml" \
            --seeds 0,1,2 --vmap-seeds --timeout $t "${common[@]}" --runs-dir /tmp/tts$kind$sfx \
            --compile-cache "$cache" --out "$out/time_to_satisfaction_${case}${kind}${sfx}_gpu.json" 2>&1 | tee -a "$log"
        tail -n 3 /tmp/tts$kind$sfx/${case}_seeds.log >>"$log" 2>/dev/null
        cp /tmp/tts$kind$sfx/${case}_seeds/seeds.csv "$out/${case}${kind}_seeds${sfx}_gpu.csv" 2>/dev/null
    done
    t=$(left 90)
    [ "$t" -gt 30 ] && [ "${COST_AXES:-updates}" != none ] && timeout "$t" python3 benchmarks/cost_model.py --axes "${COST_AXES:-updates}" --updates 1,4,16,64 \
        --out "$out/cost_model_gpu.json" --plot "$out/cost_model_gpu.png" 2>&1 | tee -a "$log"
    ;;
sweep)
    deadline=$((SECONDS + ${BUDGET:-300}))
    case=${SWEEP_CASE:-spacecraft}
    for point in ${SWEEP_POINTS:-16:8 256:8 1024:8 64:2 64:32}; do
        n=${point%%:*}; u=${point##*:}
        t=$(left 45); [ "$t" -gt 20 ] || break
        timeout $((t + 10)) python3 benchmarks/time_to_satisfaction.py --configs "${CONFIG_DIR:-experiments/paper}/$case.toml" \
            --seeds 0,1,2 --vmap-seeds --timeout $t "${common[@]}" \
            --override sac.num_envs=$n --override sac.updates_per_step=$u --runs-dir /tmp/sweep_${n}_$u \
            --out "$out/tts_sweep_${case}_n${n}_u${u}_gpu.json" 2>&1 | tee -a "$log"
    done
    ;;
preset)
    deadline=$((SECONDS + ${BUDGET:-560}))
    dir=${CONFIG_DIR:-experiments/paper}; read -ra cases <<<"${CASES:-spacecraft turtlebot}"
    cfgs=(); for c in "${cases[@]}"; do cfgs+=("$dir/$c.toml"); done
    mapfile -t gpu_ovs < <(python3 benchmarks/gpu/preset_compare.py --overrides gpu "${cfgs[@]}")
    echo "gpu side: ${gpu_ovs[*]}" | tee -a "$log"
    for p in cpu gpu; do
        ovs=(--override "run.total_steps=${TOTAL:-100000000}")
        if [ "$p" = cpu ]; then ovs+=(--override sac.preset=cpu); else for o in "${gpu_ovs[@]}"; do ovs+=(--override "$o"); done; fi
        sides=$([ "$p" = cpu ] && echo 2 || echo 1)  # this side and those after it share what is left
        t=$(( (deadline - SECONDS - 20) / (sides * ${#cases[@]}) )); [ -n "${TIMEOUT:-}" ] && t=$(left "$TIMEOUT")
        [ "$t" -gt 20 ] || break
        timeout $((t * ${#cases[@]} + 15)) python3 benchmarks/time_to_satisfaction.py --configs "$(IFS=,; echo "${cfgs[*]}")" \
            --seeds 0,1,2 --vmap-seeds --timeout "$t" "${common[@]}" "${ovs[@]}" --runs-dir "/tmp/preset_$p" \
            --out "$out/time_to_satisfaction_preset_${p}_gpu.json" 2>&1 | tee -a "$log"
        for c in "${cases[@]}"; do
            tail -n 3 "/tmp/preset_$p/${c}_seeds.log" >>"$log" 2>/dev/null
            for f in seeds.csv config.toml; do cp "/tmp/preset_$p/${c}_seeds/$f" "$out/${c}_preset_${p}_$f" 2>/dev/null; done
        done
    done
    python3 benchmarks/gpu/preset_compare.py --compare "$out/time_to_satisfaction_preset_cpu_gpu.json" \
        "$out/time_to_satisfaction_preset_gpu_gpu.json" --json "$out/preset_compare_gpu.json" 2>&1 | tee -a "$log"
    ;;
grid)
    IFS=';' read -ra vs <<<"${VARIANTS:--}"
    rm -rf /tmp/grid; mkdir -p /tmp/grid
    for c in ${CONFIGS:?CONFIGS: config files}; do
        i=0
        for v in "${vs[@]}"; do
            [ "$v" = - ] && v=""
            d=/tmp/grid/$(basename "$c" .toml)_v$i; mkdir -p "$d"; echo "$d: $v" | tee -a "$log" "$d/variant.txt"
            # shellcheck disable=SC2086
            timeout "${BUDGET:-300}" python3 -m stt_rl.train "$c" $v sac.num_seeds=${SEEDS:-3} \
                run.out_dir="$d/run" run.figures=false run.tensorboard=false run.stop_at_satisfaction=true \
                --no-eval >"$d/log.txt" 2>&1 &
            i=$((i + 1))
        done
    done
    wait
    for d in /tmp/grid/*/; do tail -n 5 "$d/log.txt" >"$d/log_tail.txt"; cp "$d/run/metrics.csv" "$d/run/seeds.csv" "$d/run/config.toml" "$d" 2>/dev/null; done
    tar czf "$out/grid.tgz" --exclude=run --exclude=checkpoints -C /tmp grid
    ;;
variants)
    IFS=';' read -ra vs <<<"${VARIANTS:?VARIANTS: ';'-separated override lists}"
    i=0
    for v in "${vs[@]}"; do
        d=/tmp/variants/v$i; mkdir -p "$d"; echo "v$i: $v" | tee -a "$log"
        # shellcheck disable=SC2086
        timeout "${BUDGET:-380}" python3 -m stt_rl.train experiments/paper/cartpole.toml $v sac.num_seeds=${SEEDS:-3} \
            run.out_dir="$d/run" run.figures=false run.tensorboard=false run.stop_at_satisfaction=true \
            --no-eval >"$d/log.txt" 2>&1 &
        i=$((i + 1))
    done
    copy() { for j in $(seq 0 $((i - 1))); do for f in metrics.csv seeds.csv; do
        cp /tmp/variants/v$j/run/$f "$out/v${j}_$f" 2>/dev/null; done
        tail -n 5 /tmp/variants/v$j/log.txt >"$out/v${j}_log_tail.txt" 2>/dev/null; done; }
    while [ -n "$(jobs -r)" ]; do sleep 20; copy; done
    copy
    ;;
cost)
    timeout 560 python3 benchmarks/cost_model.py --out "$out/cost_model_gpu.json" \
        --plot "$out/cost_model_gpu.png" 2>&1 | tee -a "$log"
    ;;
*)
    echo "unknown phase $phase" >&2
    exit 2
    ;;
esac
