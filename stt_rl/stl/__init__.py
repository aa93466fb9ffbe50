"""stt_rl.stl: STL formulas, the spec language, spec files and robustness in JAX."""
from .formula import *  # noqa: F401,F403
from .formula import __all__ as _formula_all
from .printer import to_text

__all__ = list(_formula_all) + ["to_text"]
