"""stt-rl: STL specs -> spatiotemporal tubes -> tube reward -> time-aware SAC, end to end in JAX."""

__version__ = "0.1.0"
__all__ = ["load_policy", "__version__"]


def __getattr__(name):
    # load_policy on first use: `import stt_rl` stays free of jax (the CLI's --help, the spec tools).
    if name == "load_policy":
        from stt_rl.policy import load_policy
        return load_policy
    raise AttributeError(f"module 'stt_rl' has no attribute {name!r}")
