"""stt_rl.stl: STL formulas, the spec language, spec files and robustness in JAX."""
from .errors import SpecError
from .formula import *  # noqa: F401,F403
from .formula import __all__ as _formula_all
from .parser import RESERVED, parse
from .printer import to_text
from .robustness import (MAX_SAMPLES, UNTIL_CONVENTIONS, interval_samples, robustness,
                         robustness_trace, samples_needed, satisfied)
from .spec import Spec, load_spec, spec_from_dict, spec_from_toml

__all__ = list(_formula_all) + [
    "SpecError", "parse", "RESERVED", "to_text",
    "robustness", "robustness_trace", "satisfied", "samples_needed", "interval_samples",
    "UNTIL_CONVENTIONS", "MAX_SAMPLES", "Spec", "load_spec", "spec_from_dict", "spec_from_toml",
]
