#!/bin/bash
source benchmarks/gpu/setup.sh > $OUT/setup.txt 2>&1
nvidia-smi --query-gpu=name --format=csv,noheader >> $OUT/setup.txt
timeout 150 python3 benchmarks/time_to_satisfaction.py --configs experiments/minimal/turtlebot.toml,experiments/minimal/cartpole.toml,experiments/minimal/spacecraft.toml --seeds 0,1,2 --vmap-seeds --timeout 60 --override run.figures=false --override run.tensorboard=false --runs-dir /tmp/tts --out $OUT/time_to_satisfaction_minimal_cases_dec24_eve_gpu.json > $OUT/log_tts.txt 2>&1
timeout 390 python3 -m benchmarks.spec_suite --vmap-seeds --jobs 2 --budget-s 90 --final-eval-grace-s 20 --override run.figures=false --override run.tensorboard=false --runs-dir /tmp/spec_suite --out $OUT/spec_suite_dec24_eve_two_at_a_time_gpu.json > $OUT/log_suite.txt 2>&1
tail -24 $OUT/log_suite.txt; tail -5 $OUT/log_tts.txt
