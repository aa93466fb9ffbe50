"""The errors of stt_rl.tubes. Each names what was wrong and where, in one line where it can."""
from __future__ import annotations

__all__ = ["TubeInfeasibleError", "TubeTimeoutError", "TubeFileError", "TubeSettingsError",
           "TubeSizeError"]


class TubeInfeasibleError(RuntimeError):
    """No tube of the requested form satisfies the spec. ``.culprits`` lists
    (sub-formula, time window) pairs the solver could not meet together."""

    def __init__(self, message: str, culprits=()):
        super().__init__(message)
        self.culprits = list(culprits)


class TubeTimeoutError(TimeoutError):
    """The MILP solver hit its time limit before finding any valid tube."""


class TubeFileError(ValueError):
    """A tube file that cannot be read: missing, not UTF-8, not JSON, another schema or version,
    or fields of the wrong shape. ``.path`` is the file, ``.key`` the field (or None)."""

    def __init__(self, path, message: str, key: str | None = None):
        self.path, self.key, self.message = None if path is None else str(path), key, message
        where = ", ".join(x for x in (self.path, None if key is None else f"key '{key}'") if x)
        super().__init__(f"{where}: {message}" if where else message)


class TubeSettingsError(ValueError):
    """A synthesis setting of the wrong type or out of range. ``.key`` is the setting's name
    (a SynthesisSettings field), so a CLI or config can say where it came from."""

    def __init__(self, key: str, message: str):
        self.key, self.message = key, message
        super().__init__(f"{key}: {message}")


class TubeSizeError(ValueError):
    """The MILP or the verification grid would exceed a resource bound (checked before the
    arrays are built)."""
