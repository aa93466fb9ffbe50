"""stt_rl.tubes: spatiotemporal tubes for STL specs -- the Tube type, a sound MILP synthesizer
(synthesize), an independent checker (verify), plots and a CLI (python -m stt_rl.tubes).

Modules: basis (function spaces), tube (the Tube pytree), tubefile (reading tube files),
settings (SynthesisSettings and their automatic choices, resource bounds), constraints
(formula -> constraints), milp (the MILP and its diagnosis), synthesize (the API), verify,
plot, and the CLI in __main__ with source (spec or training-config files).
"""
from .basis import Basis
from .errors import TubeFileError, TubeInfeasibleError, TubeSettingsError, TubeSizeError, TubeTimeoutError
from .settings import SynthesisSettings
from .synthesize import synthesize
from .tube import SCHEMA_VERSION, Tube
from .tubefile import load
from .verify import verify

__all__ = ["Basis", "Tube", "load", "synthesize", "verify", "TubeInfeasibleError",
           "TubeTimeoutError", "TubeFileError", "TubeSettingsError", "TubeSizeError",
           "SCHEMA_VERSION", "SynthesisSettings"]
