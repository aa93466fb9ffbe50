"""Device A/B: the planned tube of one suite spec with the planner on the host CPU (stt_rl.xla.on_host,
the default) vs on the default device (the GPU). Usage (on a GPU machine): python benchmarks/gpu/tube_on_host.py NAME {host,device}
Results: benchmarks/results/gpu/tube_host_vs_gpu_h100.json."""
import contextlib, json, sys, time
t0 = time.perf_counter()
import jax
from stt_rl import task
import stt_rl.plan as plan, stt_rl.plan.dwell as dwell
name, where = sys.argv[1], sys.argv[2]
if where == "device":
    plan.on_host = dwell.on_host = contextlib.nullcontext
cfg = task.load_config(f"benchmarks/spec_suite/specs/{name}.toml")
spec = task.spec_of(cfg)
env_cfg = task.env_config(cfg, spec)
t1 = time.perf_counter()
tube = task.tube_of(cfg, spec, env_cfg.dt, env_cfg)
t2 = time.perf_counter()
print(json.dumps({"spec": name, "planner_on": where, "backend": jax.default_backend(), "import_s": round(t1 - t0, 2),
                  "tube_s": round(t2 - t1, 2), "margin": tube.margin,
                  "ref_robustness": tube.meta["reference"]["robustness"],
                  "coef_devices": sorted({str(d) for c in tube.coefs for d in c.devices()})}))
