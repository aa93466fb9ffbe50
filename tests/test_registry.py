"""The environment registry: envs.register, envs.load_factory, envs.NAMES, and a system of one's
own (a double integrator in a file outside the repository) through the CLIs."""
from __future__ import annotations

import dataclasses
import os
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs
from envs import registry
from envs.base import AnalyticEnv
from envs.config import EnvConfig
from envs.inputs import BoxInput

# A double integrator p'' = u, |u| <= u_max, in a file of its own: what a user writes.
DOUBLE_INTEGRATOR = '''
import dataclasses

import jax.numpy as jnp

import envs
from envs import AnalyticEnv, BoxInput, EnvConfig

RUNS = []  # how often this file was executed


@dataclasses.dataclass(frozen=True)
class DoubleIntegratorConfig(EnvConfig):
    dt: float = 0.1
    horizon: float = 5.0
    initial: dict = dataclasses.field(default_factory=lambda: {"p": (-0.2, 0.2), "v": (0.0, 0.0)})
    u_max: float = 2.0


def analytic(cfg):
    h = cfg.dt

    def flow(x, u):  # exact for u held over the step
        p, v = x[..., 0], x[..., 1]
        a = u[..., 0]
        return jnp.stack([p + h * v + 0.5 * h * h * a, v + h * a], axis=-1)

    return AnalyticEnv(flow, name="double_integrator", state_names=("p", "v"),
                       input_set=BoxInput.symmetric((cfg.u_max,)), dt=cfg.dt, horizon=cfg.horizon,
                       initial=cfg.initial)


RUNS.append(1)
ENV = envs.register("{name}", analytic=analytic, config=DoubleIntegratorConfig)
'''


@pytest.fixture(autouse=True)
def clean_registry():
    saved = dict(registry._REGISTRY)
    yield
    registry._REGISTRY.clear()
    registry._REGISTRY.update(saved)


@dataclasses.dataclass(frozen=True)
class DIConfig(EnvConfig):
    dt: float = 0.1
    horizon: float = 2.0
    initial: dict = dataclasses.field(default_factory=lambda: {"p": (0.0, 0.0), "v": (1.0, 1.0)})
    u_max: float = 1.0


def di(cfg):
    flow = lambda x, u: jnp.stack([x[..., 0] + cfg.dt * x[..., 1], x[..., 1] + cfg.dt * u[..., 0]], -1)
    return AnalyticEnv(flow, name="di", state_names=("p", "v"), input_set=BoxInput.symmetric((cfg.u_max,)),
                       dt=cfg.dt, horizon=cfg.horizon, initial=cfg.initial)


def test_builtins_are_registered_and_names_is_a_view():
    assert envs.NAMES[:3] == ("turtlebot", "cartpole", "spacecraft")
    for name in envs.NAMES:
        assert set(envs.registration(name).backends) == {"analytic", "mjx"}
    envs.register("di", analytic=di, config=DIConfig)
    assert envs.NAMES[-1] == "di" and isinstance(envs.NAMES, tuple)
    from envs import NAMES  # the from-import reads the registry too
    assert "di" in NAMES


def test_a_registered_env_builds_and_steps_like_the_builtins():
    reg = envs.register("di", analytic=di, config=DIConfig)
    assert reg.backends == ("analytic",)
    cfg = envs.config("di", u_max=3.0)
    assert isinstance(cfg, DIConfig) and cfg.u_max == 3.0 and cfg.horizon == 2.0
    bare = envs.dynamics("di", u_max=3.0)
    assert bare.state_names == ("p", "v") and bare.input_set.high == (3.0,)
    env = envs.make("di", num_envs=2)  # the standard wrapper stack
    s = env.reset(jax.random.PRNGKey(0))
    s = jax.jit(env.step)(s, jnp.ones((2, 1)))
    np.testing.assert_allclose(np.asarray(s.obs[:, :2]), [[0.1, 1.1], [0.1, 1.1]], rtol=1e-6)
    with pytest.raises(TypeError, match="unknown DIConfig keys \\['mass'\\]"):
        envs.config("di", mass=1.0)


def test_registry_errors_are_clear():
    with pytest.raises(ValueError, match="unknown environment 'nope'; registered: turtlebot, cartpole, spacecraft"):
        envs.dynamics("nope")
    envs.register("di", analytic=di, config=DIConfig)
    envs.register("di", analytic=di, config=DIConfig)  # the same registration again: a no-op
    with pytest.raises(ValueError, match="'di' is already registered .*replace=True"):
        envs.register("di", analytic=lambda cfg: di(cfg), config=DIConfig)
    envs.register("di", analytic=lambda cfg: di(cfg), config=DIConfig, replace=True)
    with pytest.raises(ValueError, match="'di' has no mjx backend; it has: analytic"):
        envs.dynamics("di", "mjx")
    with pytest.raises(ValueError, match="unknown backend 'brax'"):
        envs.dynamics("di", "brax")
    with pytest.raises(ValueError, match="at least one factory"):
        envs.register("x")
    with pytest.raises(ValueError, match="identifier-like"):
        envs.register("has space", analytic=di)

    class Undecorated(EnvConfig):  # its fields would not be dataclass fields
        k: float = 1.0

    @dataclasses.dataclass(frozen=True)
    class NoDefault(EnvConfig):
        k: float = dataclasses.field(kw_only=True)

    with pytest.raises(TypeError, match="must be a frozen dataclass"):
        envs.register("m", analytic=di, config=Undecorated)
    with pytest.raises(TypeError, match="needs a default"):
        envs.register("m", analytic=di, config=NoDefault)
    with pytest.raises(TypeError, match="subclass of envs.config.EnvConfig"):
        envs.register("m", analytic=di, config=dict)
    envs.register("bad", analytic=lambda cfg: "not an env", config=DIConfig)
    with pytest.raises(TypeError, match="returned a str, not an envs.DynamicsEnv"):
        envs.dynamics("bad")


def _write(path, text):
    path.write_text(textwrap.dedent(text))
    return path


def test_load_factory_imports_a_file_by_path_once(tmp_path):
    f = _write(tmp_path / "double_integrator.py", DOUBLE_INTEGRATOR.replace("{name}", "double_integrator"))
    reg = envs.load_factory(f"{f}:ENV")
    assert reg.name == "double_integrator" and "double_integrator" in envs.NAMES
    again = envs.load_factory("double_integrator.py:ENV", base_dir=str(tmp_path))  # relative to base_dir
    assert again is reg
    module = reg.analytic.__globals__
    assert module["RUNS"] == [1]  # executed once
    registry._REGISTRY.pop("double_integrator")  # e.g. a registry reset: loading registers it again
    assert envs.load_factory(f"{f}:ENV").name == "double_integrator"
    env = envs.dynamics("double_integrator", u_max=1.0)
    assert env.state_names == ("p", "v") and env.input_set.low == (-1.0,)


def test_load_factory_from_a_module_and_a_bare_callable(tmp_path, monkeypatch):
    pkg = tmp_path / "my_systems"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    _write(pkg / "di.py", """
        import dataclasses
        from envs import AnalyticEnv, BoxInput, EnvConfig

        @dataclasses.dataclass(frozen=True)
        class Cfg(EnvConfig):
            initial: dict = dataclasses.field(default_factory=lambda: {"p": (0, 1)})

        def integrator(cfg):
            return AnalyticEnv(lambda x, u: x + cfg.dt * u, name="integrator", state_names=("p",),
                               input_set=BoxInput.symmetric((1.0,)), dt=cfg.dt, horizon=cfg.horizon,
                               initial=cfg.initial)

        integrator.config = Cfg
    """)
    monkeypatch.syspath_prepend(str(tmp_path))
    reg = envs.load_factory("my_systems.di:integrator")
    assert reg.name == "integrator" and reg.config.__name__ == "Cfg"
    assert envs.load_factory("my_systems.di:integrator") is reg
    assert envs.dynamics("integrator").initial == {"p": (0.0, 1.0)}


def test_load_factory_errors_name_what_is_wrong(tmp_path):
    with pytest.raises(envs.FactoryError, match="expected 'pkg.module:attr' or 'path/to/file.py:attr'"):
        envs.load_factory("no_colon")
    with pytest.raises(envs.FactoryError, match="no such file: .*missing.py"):
        envs.load_factory(f"{tmp_path}/missing.py:ENV")
    with pytest.raises(envs.FactoryError, match="no module named 'no_such_pkg'"):
        envs.load_factory("no_such_pkg.mod:ENV")
    f = _write(tmp_path / "ok.py", "X = 3\ndef make(cfg):\n    pass\n")
    with pytest.raises(envs.FactoryError, match="has no attribute 'ENV' \\(it has: X, make\\)"):
        envs.load_factory(f"{f}:ENV")
    with pytest.raises(envs.FactoryError, match="X is a int"):
        envs.load_factory(f"{f}:X")
    f = _write(tmp_path / "broken.py", "import envs\n\ndef f(:\n    pass\n")
    with pytest.raises(envs.FactoryError, match="SyntaxError at .*broken.py:3"):
        envs.load_factory(f"{f}:f")
    f = _write(tmp_path / "raises.py", "import envs\n\nraise RuntimeError('no licence')\n")
    with pytest.raises(envs.FactoryError, match="RuntimeError at .*raises.py:3: no licence"):
        envs.load_factory(f"{f}:f")


# ------------------------------------------------------------------ through the CLIs ([env] factory)

def test_own_system_trains_evaluates_resumes_exports_and_renders(tmp_path):
    """Through the CLIs, in-process: the config's [env] factory brings the file (a path relative
    to the config), the tube is planned for its dynamics (the default), and the exported policy
    runs from its folder alone."""
    import stt_rl
    from stt_rl import evaluate, export, render, train

    outside = tmp_path / "elsewhere"
    outside.mkdir()
    _write(outside / "di_env.py", DOUBLE_INTEGRATOR.replace("{name}", "double_integrator"))
    run = tmp_path / "run"
    cfg = outside / "di.toml"
    factory = 'factory = "di_env.py:ENV"'  # relative to the config file
    cfg.write_text(textwrap.dedent(f"""
        [env]
        {factory}
        name = "double_integrator"
        [spec]
        variables = ["p", "v"]
        horizon = 5.0
        formula = "F[3,5] (p >= 0.8 & p <= 1.2)"
        initial = {{ p = [-0.2, 0.2], v = [0.0, 0.0] }}
        [tube]
        shape = "rect"
        [sac]
        num_envs = 16
        batch_size = 64
        hidden_sizes = [32, 32]
        learning_starts = 256
        [run]
        total_steps = 1024
        eval_every = 512
        eval_episodes = 16
        final_eval_episodes = 16
        out_dir = "{run}"
        tensorboard = false
        figures = false
    """))
    assert train.main([str(cfg)]) == 0
    assert os.path.isfile(run / "metrics.csv")
    assert evaluate.main([str(run), "--episodes", "8", "--no-figures"]) == 0
    assert train.main(["--resume", str(run), "--no-eval"]) == 0
    assert render.main([str(run), "--episodes", "2", "-o", str(tmp_path / "di.gif"), "--fps", "5"]) == 0
    assert os.path.getsize(tmp_path / "di.gif") > 0
    assert export.main([str(run), "-o", str(tmp_path / "policy"), "--check-samples", "64"]) == 0
    pi = stt_rl.load_policy(tmp_path / "policy", backend="numpy")
    assert pi.state_names == ("p", "v") or list(pi.state_names) == ["p", "v"]
    u = pi(np.array([[0.0, 0.0], [0.1, 0.0]]), np.array([0.0, 1.0]))
    assert u.shape == (2, 1) and np.all(np.isfinite(u))
