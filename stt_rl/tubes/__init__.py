"""stt_rl.tubes: spatiotemporal tubes for STL specs -- the Tube type, a sound MILP synthesizer
(synthesize), an independent checker (verify), plots and a CLI (python -m stt_rl.tubes)."""
from .basis import Basis
from .tube import SCHEMA_VERSION, Tube, TubeInfeasibleError, TubeTimeoutError, load

__all__ = ["Basis", "Tube", "load", "synthesize", "verify", "TubeInfeasibleError",
           "TubeTimeoutError", "SCHEMA_VERSION", "SynthesisSettings"]

from .synthesize import SynthesisSettings, synthesize  # noqa: E402
from .verify import verify  # noqa: E402
