#!/usr/bin/env bash
# Train each held-out spec once: 3 seeds vmapped, stop at satisfaction, the final evaluation.
#   bash benchmarks/spec_suite/heldout/run.sh OUT_DIR     (a GPU: source benchmarks/gpu/setup.sh first)
#   NAMES="tb_gap cp_fast_dash" bash benchmarks/spec_suite/heldout/run.sh OUT_DIR   (only those; BUDGET=s a run)
set -u
out=${1:?OUT_DIR}
here=$(dirname "$0")
mkdir -p "$out/logs"
if [ -n "${NAMES:-}" ]; then files=(); for n in $NAMES; do files+=("$here/$n.toml"); done; else files=("$here"/*.toml); fi
for f in "${files[@]}"; do
    n=$(basename "$f" .toml)
    start=$SECONDS
    timeout "${BUDGET:-300}" python3 -m stt_rl.train "$f" run.stop_at_satisfaction=true run.figures=false \
        run.tensorboard=false sac.num_seeds=3 "run.out_dir=$out/runs/$n" >"$out/logs/$n.log" 2>&1
    echo "$n: exit $? after $((SECONDS - start)) s" >>"$out/summary.txt"
    grep "tube:\|tracker alone\|satisfied\|error\|found\|final evaluation\|note:" "$out/logs/$n.log" | tail -6 >>"$out/summary.txt"
    cp "$out/runs/$n/seeds.csv" "$out/logs/${n}_seeds.csv" 2>/dev/null
done
cat "$out/summary.txt"
