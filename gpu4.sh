#!/bin/bash
source benchmarks/gpu/setup.sh > $OUT/setup.txt 2>&1
nvidia-smi --query-gpu=name --format=csv,noheader >> $OUT/setup.txt
mkdir -p /tmp/hoA /tmp/hoB; i=0
for f in benchmarks/spec_suite/heldout/*.toml; do if [ $((i % 2)) = 0 ]; then cp $f /tmp/hoA/; else cp $f /tmp/hoB/; fi; i=$((i+1)); done
cp benchmarks/spec_suite/heldout/run.sh /tmp/hoA/; cp benchmarks/spec_suite/heldout/run.sh /tmp/hoB/
(BUDGET=60 timeout 480 bash /tmp/hoA/run.sh /tmp/outA > /dev/null 2>&1) &
(BUDGET=60 timeout 480 bash /tmp/hoB/run.sh /tmp/outB > /dev/null 2>&1) &
wait
cat /tmp/outA/summary.txt /tmp/outB/summary.txt > $OUT/heldout_dec24_eve_gpu.txt
cd /tmp && tar czf $OUT/heldout_dec24_eve_gpu_logs.tgz outA/logs outB/logs
grep -h "exit\|satisfied on every\|final evaluation\|error" $OUT/heldout_dec24_eve_gpu.txt | cut -c1-200
