"""The bare dynamics environment: physical state, input map and clock, nothing else.

`DynamicsEnv` is an `Env` (brax's interface, envs.interface). Its observation is the physical state x (in `state_names` order), its
reward is 0 and it never ends an episode: the tube reward, the time feature, the horizon, auto-reset,
disturbances and NaN handling are wrappers (`envs.wrappers`). A backend supplies four methods:
`init_pipeline(x0)`, `pipeline_step(pipeline_state, u)`, `physical_state(pipeline_state)` and
`with_physical_state(pipeline_state, x)`. The analytic backends keep x in obs alone
(pipeline_state None).

State layout (the contract the wrappers and the trainer read):
  obs              x, float32 [n]
  info["u"]        physical input applied by the last step, float32 [m] (zeros after reset)
  info["step"]     steps since reset, int32; the state's time is step * dt
  info["rng"]      PRNG key owned by the episode: reset draws x0 from it, wrappers split it
"""
from __future__ import annotations

import sys
from typing import Callable, Mapping, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from envs.interface import Env, State

Array = jax.Array


def state_indices(names: Sequence[str], state_names: Sequence[str]) -> np.ndarray:
    """The positions of `names` (spec, tube or any variables) in `state_names`, the env's state
    order, as an int array; a name that is not a state variable is a ValueError naming it."""
    state_names = tuple(state_names)
    missing = [v for v in names if v not in state_names]
    if missing:
        raise ValueError(f"variables {list(missing)} are not in the state {state_names}")
    return np.asarray([state_names.index(v) for v in names], np.int32).reshape(len(names))


def initial_box(initial: Mapping[str, Sequence[float] | float], state_names: Sequence[str]):
    """(lo, hi) arrays of the initial box, in state order; every state variable must be given."""
    unknown = sorted(set(initial) - set(state_names))
    missing = [n for n in state_names if n not in initial]
    if unknown or missing:
        what = "; ".join(([f"unknown variables {unknown}"] if unknown else [])
                         + ([f"no interval for {missing}"] if missing else []))
        raise ValueError(f"initial set: {what}; the state is {tuple(state_names)}")
    lo, hi = [], []
    for name in state_names:
        iv = np.atleast_1d(np.asarray(initial[name], np.float64))
        a, b = (float(iv[0]), float(iv[-1]))
        if b < a:
            raise ValueError(f"initial set: {name} = [{a}, {b}] has lo > hi")
        lo.append(a)
        hi.append(b)
    return np.asarray(lo, np.float32), np.asarray(hi, np.float32)


def fill_initial(initial: Mapping[str, Sequence[float]], default: Mapping[str, Sequence[float]],
                 env_name: str, note=None) -> dict:
    """`initial` (a spec's box, which may leave state variables free) with the env's `default`
    interval for each variable of `default` it leaves out, and a line to `note` (default: stderr)
    naming them; `initial` as it is where it names a variable `default` lacks (initial_box
    reports it)."""
    init = {k: tuple(v) for k, v in initial.items()}
    free = [k for k in default if k not in init]
    if not free or not all(k in default for k in init):
        return init
    print(f"note: the spec's initial set leaves {', '.join(free)} free: they start in the {env_name} "
          "env's default box (" + ", ".join(f"{k} in [{default[k][0]:g}, {default[k][1]:g}]" for k in free)
          + ")", file=note or sys.stderr)
    return {k: init.get(k, tuple(default[k])) for k in default}


class DynamicsEnv(Env):
    """Physical dynamics with actions in [-1, 1]^m; subclasses provide the pipeline."""

    def __init__(self, *, name: str, state_names: Sequence[str], input_set, dt: float, horizon: float,
                 initial: Mapping[str, Sequence[float]], backend: str):
        self.name = name
        self.state_names = tuple(state_names)
        self.input_set = input_set
        self.dt = float(dt)
        self.horizon = float(horizon)
        if self.dt <= 0 or self.horizon <= 0:
            raise ValueError(f"dt and horizon must be positive, got dt={dt}, horizon={horizon}")
        self.initial = {k: tuple(float(v) for v in np.atleast_1d(initial[k])) for k in initial}
        self._init_lo, self._init_hi = initial_box(initial, self.state_names)
        self._backend = backend

    # -- what a backend provides -------------------------------------------------------------
    def init_pipeline(self, x0: Array):
        """The backend's pipeline state for the physical state x0."""
        raise NotImplementedError

    def pipeline_step(self, pipeline_state, u: Array):
        """The backend's pipeline state after one step of dt with the physical input u held."""
        raise NotImplementedError

    def physical_state(self, pipeline_state) -> Array:
        """The physical state x [n] of a pipeline state."""
        raise NotImplementedError

    def with_physical_state(self, pipeline_state, x: Array):
        """The pipeline state with its physical state set to x."""
        raise NotImplementedError

    # -- brax Env ----------------------------------------------------------------------------
    @property
    def input_limit(self):
        """The physical input set (`BoxInput(low, high)` or `BallInput(radius, dim)`)."""
        return self.input_set

    @property
    def n_state(self) -> int:
        """n, the length of the physical state."""
        return len(self.state_names)

    @property
    def num_steps(self) -> int:
        """Steps in one episode: round(horizon / dt)."""
        return int(round(self.horizon / self.dt))

    def sample_initial(self, rng: Array) -> Array:
        """x0 drawn uniformly from the initial box with key rng."""
        return jax.random.uniform(rng, (self.n_state,), jnp.float32, self._init_lo, self._init_hi)

    def reset(self, rng: Array) -> State:
        """A state at step 0 with x0 from the initial box, drawn from rng (the episode keeps the rest of it)."""
        if jnp.issubdtype(rng.dtype, jax.dtypes.prng_key):
            rng = jax.random.key_data(rng)  # raw keys select cleanly under jnp.where
        rng, key = jax.random.split(rng)
        x0 = self.sample_initial(key)
        ps = self.init_pipeline(x0)
        info = {
            "u": jnp.zeros((self.action_size,), jnp.float32),
            "step": jnp.zeros((), jnp.int32),
            "rng": rng,
        }
        zero = jnp.zeros((), jnp.float32)
        return State(pipeline_state=ps, obs=self.physical_state(ps), reward=zero, done=zero,
                     metrics={}, info=info)

    def step(self, state: State, action: Array) -> State:
        """One step of dt from `state` with `action` in [-1, 1]^m mapped onto the input set."""
        u = self.input_set.to_physical(action)
        ps = self.pipeline_step(state.pipeline_state, u)
        info = dict(state.info)
        info["u"] = u
        info["step"] = state.info["step"] + 1
        zero = jnp.zeros_like(state.reward)
        return state.replace(pipeline_state=ps, obs=self.physical_state(ps), reward=zero,
                             done=zero, info=info)

    def replace_physical_state(self, state: State, x: Array) -> State:
        """The same state with its physical state set to x (used by `Disturbance`)."""
        ps = self.with_physical_state(state.pipeline_state, x)
        return state.replace(pipeline_state=ps, obs=self.physical_state(ps))

    @property
    def observation_size(self) -> int:
        """n: the observation is the physical state."""
        return self.n_state

    @property
    def action_size(self) -> int:
        """m, the input dimension."""
        return self.input_set.dim

    @property
    def backend(self) -> str:
        """'analytic' or 'mjx'."""
        return self._backend


class AnalyticEnv(DynamicsEnv):
    """A closed-form or RK4 flow x+ = flow(x, u) with u held over the step.

    The state lives in obs[..., :n] alone (pipeline_state is None): one array fewer to carry and
    select in every wrapper, which XLA:CPU rewards (it duplicates work into each output's fusion).
    """

    def __init__(self, flow: Callable[[Array, Array], Array], **kw):
        super().__init__(backend="analytic", **kw)
        self._flow = flow

    def flow(self, x: Array, u: Array) -> Array:
        """The physical step x_{t+1} = flow(x_t, u_t) with u held over dt."""
        return self._flow(x, u)

    def reset(self, rng: Array) -> State:
        """The DynamicsEnv reset(rng) without a pipeline state (x lives in obs)."""
        state = super().reset(rng)
        return state.replace(pipeline_state=None)

    def init_pipeline(self, x0):
        """x0 itself (the analytic state is the physical state)."""
        return x0

    def physical_state(self, x):
        """x itself."""
        return x

    def step(self, state: State, action: Array) -> State:
        """One step of the flow from `state` with `action` in [-1, 1]^m mapped onto the input set."""
        u = self.input_set.to_physical(action)
        x = self._flow(state.obs[..., :self.n_state], u)
        if jax.default_backend() == "cpu":
            # One materialized next state: XLA:CPU otherwise fuses the flow into each consumer of
            # it (the tube reward, the NaN guard, the auto-reset) and computes it again in each,
            # which cost the turtlebot's unicycle (sin, cos, sinc) 1.3-1.5x of its steps/s.
            x = jax.lax.optimization_barrier(x)
        info = dict(state.info)
        info["u"] = u
        info["step"] = state.info["step"] + 1
        zero = jnp.zeros_like(state.reward)
        return state.replace(obs=x, reward=zero, done=zero, info=info)

    def replace_physical_state(self, state: State, x: Array) -> State:
        """`state` with its physical state (obs) set to x."""
        return state.replace(obs=x)


def rk4(f: Callable[[Array, Array], Array], x: Array, u: Array, dt: float, substeps: int) -> Array:
    """`substeps` classical RK4 steps of x' = f(x, u) over dt, unrolled so XLA fuses them."""
    h = dt / substeps
    for _ in range(substeps):
        k1 = f(x, u)
        k2 = f(x + (0.5 * h) * k1, u)
        k3 = f(x + (0.5 * h) * k2, u)
        k4 = f(x + h * k3, u)
        x = x + (h / 6.0) * (k1 + 2.0 * (k2 + k3) + k4)
    return x


def rk4_components(f: Callable[[tuple, Array], tuple], x: Array, u: Array, dt: float,
                   substeps: int) -> Array:
    """`rk4` with the state split into its components: f maps a tuple of [...] arrays (and u) to
    the tuple of their derivatives. The same arithmetic as `rk4` (equal results), but no stacked
    [..., n] intermediates between the stages, so XLA keeps the whole step in one fused loop."""
    h = dt / substeps
    xs = tuple(x[..., i] for i in range(x.shape[-1]))
    axpy = lambda a, y, k: tuple(yi + a * ki for yi, ki in zip(y, k))
    for _ in range(substeps):
        k1 = f(xs, u)
        k2 = f(axpy(0.5 * h, xs, k1), u)
        k3 = f(axpy(0.5 * h, xs, k2), u)
        k4 = f(axpy(h, xs, k3), u)
        xs = tuple(xi + (h / 6.0) * (a + 2.0 * (b + c) + d) for xi, a, b, c, d in zip(xs, k1, k2, k3, k4))
    return jnp.stack(xs, axis=-1)


def on_stacked(f: Callable[[tuple, Array], tuple], x: Array, u: Array) -> Array:
    """A derivative on the state's components, applied to the stacked state [..., n]."""
    return jnp.stack(f(tuple(x[..., i] for i in range(x.shape[-1])), u), axis=-1)


def rk4_platform(f: Callable[[tuple, Array], tuple], x: Array, u: Array, dt: float,
                 substeps: int) -> Array:
    """RK4 of x' = f(x, u), f on the state's components, in the layout that XLA runs fastest on
    the default backend (chosen when traced): `rk4_components` on a GPU, where it is 2x the
    stacked form for the cart-pole (14.9G against 6.9G bare steps/s at 1M envs, H100), and
    `rk4` on the stacked state on the CPU, where the components cost the cart-pole 1.3-1.8x.
    The two agree to float32 rounding."""
    if jax.default_backend() == "cpu":
        return rk4(lambda s, a: on_stacked(f, s, a), x, u, dt, substeps)
    return rk4_components(f, x, u, dt, substeps)

