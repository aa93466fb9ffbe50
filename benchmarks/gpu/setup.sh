#!/usr/bin/env bash
# Set up a GPU machine that has jax with CUDA but not the rest of our dependencies, and no network:
# install the wheels carried in .whl/ (see README, "Scaling to a GPU"). .whl/*.whl: brax, mujoco,
# mujoco-mjx and their pure-Python needs; .whl/extra/*.whl: flax, optax, chex, orbax-checkpoint, pillow and
# theirs, installed only when the machine lacks one of those.
# Usage: source benchmarks/gpu/setup.sh
export XLA_PYTHON_CLIENT_PREALLOCATE=false  # several runs share one GPU (the suites)
echo "setup.sh: $(python3 --version)"
# The wheels built for this Python (or for any): one built for another (mujoco-core's cp311 on a
# 3.12 machine) is skipped with a note, not the end of the set-up (the analytic envs need no
# MuJoCo). All in one pip call: with --target, each call replaces the top-level folders it
# writes, and mujoco, mujoco-core and mujoco-mjx all write mujoco/.
py=$(python3 -c 'import sys; print(f"cp{sys.version_info[0]}{sys.version_info[1]}")')
wheels=()
for w in .whl/*.whl; do
    b=$(basename "$w")
    if [[ "$b" =~ -cp[0-9]+- && "$b" != *"-$py-"* ]]; then echo "setup.sh: skipped $b (not for $py)"; continue; fi
    wheels+=("$w")
done
python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade --target /tmp/site "${wheels[@]}" \
    >/dev/null 2>&1 || echo "setup.sh: pip could not install ${wheels[*]}"
export PYTHONPATH="/tmp/site:$PWD${PYTHONPATH:+:$PYTHONPATH}"
missing=$(python3 - <<'PY'
import importlib
out = []
for m in ("flax", "optax", "chex", "orbax.checkpoint", "PIL"):
    try:
        importlib.import_module(m)
    except Exception:
        out.append(m)
print(" ".join(out))
PY
)
if [ -n "$missing" ]; then
    echo "setup.sh: the machine lacks $missing: installing .whl/extra"
    python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade --target /tmp/site .whl/extra/*.whl || return 1
fi
export PYTHONUNBUFFERED=1
python3 - <<'PY'
import importlib
import jax
have = {}
for m in ("flax", "optax", "orbax.checkpoint", "brax", "mujoco", "mujoco.mjx"):
    try:
        have[m] = getattr(importlib.import_module(m), "__version__", "ok")
    except Exception as e:  # noqa: BLE001 -- reported, the analytic envs run without MuJoCo
        have[m] = f"missing ({type(e).__name__})"
print("jax", jax.__version__, jax.devices(), have)
PY
