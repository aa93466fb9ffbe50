"""stt_rl.tubes: spatiotemporal tubes for STL specs -- the Tube type, a sound MILP synthesizer
(synthesize), an independent checker (verify), plots and a CLI (python -m stt_rl.tubes)."""
from .basis import Basis
from .tube import SCHEMA_VERSION, Tube, TubeInfeasibleError, TubeTimeoutError, load

__all__ = ["Basis", "Tube", "load", "synthesize", "verify", "TubeInfeasibleError",
           "TubeTimeoutError", "SCHEMA_VERSION"]


def __getattr__(name):  # lazy: synthesis pulls in scipy, verify pulls in stt_rl.stl
    if name == "synthesize":
        from .synthesize import synthesize
        return synthesize
    if name == "verify":
        from .verify import verify
        return verify
    raise AttributeError(name)
