"""The environment registry: a name -> its config class and one factory per backend.

    envs.register("double_integrator", analytic=make, config=DoubleIntegratorConfig)
    envs.load_factory("my_envs/double_integrator.py:ENV")     # what [env] factory = "..." calls

A factory is a callable `(cfg) -> DynamicsEnv`, `cfg` an instance of the registered config class
(a frozen dataclass, subclass of `envs.config.EnvConfig`, whose defaults give dt, horizon, the
initial set and the model parameters). A factory may also be given as the text "pkg.module:attr",
imported the first time it is used: the built-in envs register their MJX factories that way, so
that an analytic run never imports MuJoCo's MJX.
"""
from __future__ import annotations

import dataclasses
import hashlib
import importlib
import importlib.util
import os
import re
import sys
import traceback
from typing import Callable, Union

from envs.config import EnvConfig

BACKENDS = ("analytic", "mjx")
Factory = Union[Callable, str]
_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_.\-]*$")


class FactoryError(ValueError):
    """A factory text ("pkg.module:attr", "file.py:attr") that cannot be loaded."""


@dataclasses.dataclass(frozen=True)
class Registration:
    """A registered environment: its `name`, `config` class and per-backend factories."""

    name: str
    config: type
    analytic: Factory | None = None
    mjx: Factory | None = None

    @property
    def backends(self) -> tuple[str, ...]:
        return tuple(b for b in BACKENDS if getattr(self, b) is not None)

    def factory(self, backend: str) -> Callable:
        """The `(cfg) -> DynamicsEnv` callable of `backend` (imported now if given as text)."""
        if backend not in BACKENDS:
            raise ValueError(f"unknown backend {backend!r}; choose one of {BACKENDS}")
        f = getattr(self, backend)
        if f is None:
            raise ValueError(f"environment {self.name!r} has no {backend} backend; it has: "
                             f"{', '.join(self.backends)}")
        return _resolve(f, f"{self.name}.{backend}") if isinstance(f, str) else f


_REGISTRY: dict[str, Registration] = {}


def register(name: str, *, analytic: Factory | None = None, mjx: Factory | None = None,
             config: type = EnvConfig, replace: bool = False) -> Registration:
    """Register the environment `name`: `analytic` and/or `mjx` are factories `(cfg) -> DynamicsEnv`
    (or "pkg.module:attr" texts naming one), `config` the frozen config class (a subclass of
    `EnvConfig`) whose defaults `envs.config(name)` returns. Registering a taken name is an error
    unless `replace=True`. Returns the `Registration` (give it a module-level name: a config's
    `[env] factory = "file.py:NAME"` points at it)."""
    if not isinstance(name, str) or not _NAME.match(name):
        raise ValueError(f"environment name must be an identifier-like string, got {name!r}")
    if analytic is None and mjx is None:
        raise ValueError(f"register({name!r}): give at least one factory (analytic= or mjx=)")
    for backend, f in (("analytic", analytic), ("mjx", mjx)):
        if f is not None and not (callable(f) or isinstance(f, str)):
            raise TypeError(f"register({name!r}): {backend}= must be a callable (cfg) -> DynamicsEnv "
                            f"or a 'module:attr' text, got {type(f).__name__}")
    if not (isinstance(config, type) and issubclass(config, EnvConfig)):
        raise TypeError(f"register({name!r}): config= must be a subclass of envs.config.EnvConfig, "
                        f"got {config!r}")
    params = vars(config).get("__dataclass_params__")  # its own, not inherited from EnvConfig
    if params is None or not params.frozen:
        raise TypeError(f"register({name!r}): {config.__name__} must be a frozen dataclass "
                        "(@dataclasses.dataclass(frozen=True))")
    try:
        config()
    except TypeError as e:
        raise TypeError(f"register({name!r}): every field of {config.__name__} needs a default ({e})") from None
    reg = Registration(name, config, analytic, mjx)
    old = _REGISTRY.get(name)
    if old is not None and old != reg and not replace:
        raise ValueError(f"environment {name!r} is already registered (by {_origin(old)}); "
                         "pass replace=True to replace it")
    _REGISTRY[name] = reg
    return reg


def registration(name: str) -> Registration:
    """The `Registration` of `name`; an unknown name is an error listing the registered ones."""
    try:
        return _REGISTRY[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown environment {name!r}; registered: {', '.join(_REGISTRY)} "
                         "(a system of your own: envs.register, or [env] factory in the config)") from None


def names() -> tuple[str, ...]:
    """The registered environment names, in registration order."""
    return tuple(_REGISTRY)


def load_factory(text: str, *, base_dir: str | None = None) -> Registration:
    """Import what `text` names and return its registered environment.

    `text` is "pkg.module:attr" (an importable module) or "path/to/file.py:attr" (a file, imported
    by its path; a relative path is taken from `base_dir`, default the current directory). `attr`
    names either the `Registration` that the module's `envs.register(...)` call returned, or a
    callable `analytic(cfg) -> DynamicsEnv`, which is then registered under the name `attr` with
    the config class in its `config` attribute (default `EnvConfig`). Loading the same text again
    imports nothing twice and returns the same registration.
    """
    if not isinstance(text, str) or ":" not in text.strip(":"):
        raise FactoryError(f"factory {text!r}: expected 'pkg.module:attr' or 'path/to/file.py:attr'")
    target, attr = text.rsplit(":", 1)
    module = _import(target, base_dir, text)
    if not hasattr(module, attr):
        public = [k for k in vars(module) if not k.startswith("_")]
        raise FactoryError(f"factory {text!r}: {target} has no attribute {attr!r} "
                           f"(it has: {', '.join(public) or 'nothing public'})")
    obj = getattr(module, attr)
    if isinstance(obj, Registration):
        if _REGISTRY.get(obj.name) is not obj:  # e.g. the registry was reset since the import
            register(obj.name, analytic=obj.analytic, mjx=obj.mjx, config=obj.config)
        return _REGISTRY[obj.name]
    if callable(obj) and not isinstance(obj, type):
        old = _REGISTRY.get(attr)
        if old is not None and old.analytic is obj:
            return old
        return register(attr, analytic=obj, config=getattr(obj, "config", EnvConfig))
    raise FactoryError(f"factory {text!r}: {attr} is a {type(obj).__name__}; expected the Registration "
                       "that envs.register returned, or a callable analytic(cfg) -> DynamicsEnv")


def _is_path(target: str) -> bool:
    return target.endswith(".py") or "/" in target or os.sep in target


def _import(target: str, base_dir: str | None, text: str):
    if not _is_path(target):
        try:
            return importlib.import_module(target)
        except ModuleNotFoundError as e:
            if e.name and (target == e.name or target.startswith(e.name + ".")):
                raise FactoryError(f"factory {text!r}: no module named {e.name!r}") from None
            raise FactoryError(f"factory {text!r}: importing {target} failed: {_where(e, None)}") from None
        except Exception as e:
            raise FactoryError(f"factory {text!r}: importing {target} failed: {_where(e, None)}") from None
    path = os.path.abspath(os.path.join(base_dir or os.getcwd(), os.path.expanduser(target)))
    if not os.path.isfile(path):
        raise FactoryError(f"factory {text!r}: no such file: {path}")
    # One module per file, under a name that no import statement can clash with.
    stem = re.sub(r"\W", "_", os.path.splitext(os.path.basename(path))[0])
    mod_name = f"_stt_rl_env_{stem}_{hashlib.sha1(path.encode()).hexdigest()[:10]}"
    if mod_name in sys.modules:
        return sys.modules[mod_name]
    spec = importlib.util.spec_from_file_location(mod_name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[mod_name] = module  # dataclasses and pickling look the module up while it runs
    try:
        spec.loader.exec_module(module)
    except Exception as e:
        del sys.modules[mod_name]
        raise FactoryError(f"factory {text!r}: importing {path} failed: {_where(e, path)}") from None
    return module


def _where(e: BaseException, path: str | None) -> str:
    """`Type: message` with the innermost line of the user's file (or of any file) it came from."""
    if isinstance(e, SyntaxError) and e.filename:
        return f"{type(e).__name__} at {e.filename}:{e.lineno}: {e.msg}"
    frames = traceback.extract_tb(e.__traceback__)
    mine = [f for f in frames if path is None or os.path.abspath(f.filename) == path] or frames
    loc = f" at {mine[-1].filename}:{mine[-1].lineno}" if mine else ""
    return f"{type(e).__name__}{loc}: {e}"


def _resolve(text: str, what: str) -> Callable:
    module, _, attr = text.partition(":")
    f = getattr(importlib.import_module(module), attr, None)
    if not callable(f):
        raise FactoryError(f"{what}: {text!r} does not name a callable")
    return f


def _origin(reg: Registration) -> str:
    f = reg.analytic if reg.analytic is not None else reg.mjx
    return f if isinstance(f, str) else getattr(f, "__module__", "?") or "?"
