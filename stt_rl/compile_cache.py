"""JAX's persistent compilation cache for the CLIs: a rerun with the same shapes and settings
(another seed, a resume, the same config tomorrow) loads its compiled programs instead of
compiling them. The folder comes from the command line or the environment, never from a config
or a run directory (loading from it runs native code)."""
from __future__ import annotations

import os

import jax
from jax.experimental.compilation_cache import compilation_cache

from stt_rl.config import ConfigError

__all__ = ["use_compile_cache"]


def use_compile_cache(enabled: bool = True, directory: str | None = None) -> str | None:
    """Switch JAX's persistent compilation cache on (`enabled`, run.compile_cache) or off; returns
    the folder in use. The folder is `directory` (the CLIs' --compile-cache), else
    $JAX_COMPILATION_CACHE_DIR, else ~/.cache/stt-rl/xla; never a config's, since loading from it
    runs native code. Functions that compile in over 0.2 s are stored there, keyed by their
    program, shapes, flags and jax version."""
    if not enabled:
        jax.config.update("jax_enable_compilation_cache", False)
        compilation_cache.reset_cache()
        return None
    if directory:
        path, where = directory, "--compile-cache"
    elif os.environ.get("JAX_COMPILATION_CACHE_DIR"):
        path, where = os.environ["JAX_COMPILATION_CACHE_DIR"], "$JAX_COMPILATION_CACHE_DIR"
    else:
        path, where = os.path.join("~", ".cache", "stt-rl", "xla"), "the compile cache"
    path = os.path.abspath(os.path.expanduser(path))
    try:
        os.makedirs(path, exist_ok=True)
    except OSError as e:
        raise ConfigError(f"{where}: cannot create {path}: {e.strerror}") from None
    if not os.access(path, os.W_OK):
        raise ConfigError(f"{where}: {path} is not writable")
    jax.config.update("jax_enable_compilation_cache", True)
    jax.config.update("jax_compilation_cache_dir", path)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.2)
    compilation_cache.reset_cache()  # JAX decides once per process whether to use the cache: decide again
    return path
