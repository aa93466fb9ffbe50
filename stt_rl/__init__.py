"""stt-rl: STL specs -> spatiotemporal tubes -> tube reward -> time-aware SAC, end to end in JAX."""
import os

__version__ = "0.1.0"
__all__ = ["load_policy", "__version__", "XLA_CPU_FLAGS"]

# XLA's CPU backend runs its dots through XNNPACK: the SAC chunk at brax's settings (128 envs,
# batch 256, 16 updates per step, (256, 256) MLPs) ran 1.2-1.7x the env steps/s of the default in
# back-to-back runs on the (loaded, load 6-12) 2-core CPU, and compiled no slower. Added
# to XLA_FLAGS here, before jax starts its CPU backend (which reads them once), unless the user's
# XLA_FLAGS already set it; other backends ignore xla_cpu_ flags.
XLA_CPU_FLAGS = ("--xla_cpu_use_xnnpack=true",)


def _add_xla_flags(flags=XLA_CPU_FLAGS) -> None:
    have = os.environ.get("XLA_FLAGS", "")
    given = {f.split("=", 1)[0].lstrip("-") for f in have.split()}
    extra = [f for f in flags if f.split("=", 1)[0].lstrip("-") not in given]
    if extra:
        os.environ["XLA_FLAGS"] = " ".join([have, *extra]).strip()


_add_xla_flags()


def __getattr__(name):
    # load_policy on first use: `import stt_rl` stays free of jax (the CLI's --help, the spec tools).
    if name == "load_policy":
        from stt_rl.policy import load_policy
        return load_policy
    raise AttributeError(f"module 'stt_rl' has no attribute {name!r}")
