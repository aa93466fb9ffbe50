"""Training aids as wrappers: none changes the task (the spec, its monitor, the evaluation starts).

- `TubeStarts`: training episodes that start inside the tube at a random time (reference state
  initialization).
- `TubeFeatures`: the observation also carries, per tube dimension, the normalized tube error, the
  rate of the tube's centre and its move ahead: functions of the state and the time alone, from a
  table (`feature_table`, `tube_features`) that an exported policy can evaluate too.
- `TrainingEpisodeLimit`: training episodes end early, as a truncation.
- `ActionRepeat`: each action is held for k env steps.
- `ReferenceFeedback`: the policy's action is a correction to the planned reference's own
  tracker, u = sat(sat(u*(t) - K(t) (x - x*(t))) + u_pi) (residual policy learning).

`stt_rl.task` composes them into the training env (TubeStarts under the reward, the others above
the NaN guard); the evaluation env gets only `TubeFeatures`, which the policy reads.
"""
from __future__ import annotations

import math
from typing import Any, NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from envs.interface import Env, State

from envs.base import state_indices
from envs.wrappers import TimeAugmentation, Wrapper, raw_key, select

__all__ = ["TubeStarts", "TubeFeatures", "TrainingEpisodeLimit", "ActionRepeat", "tube_table",
           "reference_arrays", "reference_tracker", "ReferenceFeedback", "Tracker", "tracked_input",
           "FeatureTable", "feature_table", "tube_features", "feature_step", "OBSERVATION_PARTS",
           "observation_parts", "observation"]

FEATURE_CLIP = 10.0  # |e| and the lookahead are clipped here: far outside the tube they saturate


def tube_table(tube: Any, dt: float, num_steps: int):
    """Per step k = 0..num_steps, at t = k dt: the tube's centre c, half-width h (rect: per
    dimension; ball: the radius, repeated per dimension) and the centre's rate c' (central
    differences), float32 arrays [num_steps + 1, d]. `tube`: a Tube; `dt`: seconds per step."""
    t = np.arange(int(num_steps) + 1, dtype=np.float32) * np.float32(dt)
    a, b = (np.asarray(v, np.float64) for v in tube.at(jnp.asarray(t)))
    if tube.shape == "rect":
        c, h = (a + b) / 2, (b - a) / 2
    else:
        c, h = a, np.broadcast_to(b.reshape(-1, 1), a.shape)
    rate = np.gradient(c, float(dt), axis=0) if num_steps > 0 else np.zeros_like(c)
    return tuple(np.asarray(v, np.float32) for v in (c, h, rate))


class FeatureTable(NamedTuple):
    """What `tube_features` reads, per step k = 0..num_steps (float32 numpy arrays).

    index: [d] state indices of the tube's variables; centre, half: [K + 1, d] the tube's centre and
    half-width (>= 1e-6); rate: [K + 1, d] the centre's rate divided by the rate scale; ahead:
    [K + 1, d L] the centre's move ahead for each of the L lookahead times, over the half-width;
    dt: seconds per step; num_steps: K.
    """

    index: np.ndarray
    centre: np.ndarray
    half: np.ndarray
    rate: np.ndarray
    ahead: np.ndarray
    dt: float
    num_steps: int
    feedforward: np.ndarray = np.zeros((1, 0), np.float32)
    """[K + 1, m] the planned reference's input over its limit (or [.., 0]: none)."""

    @property
    def size(self) -> int:
        """Features per state: 2 d + d L (+ m with the reference's input)."""
        return 2 * self.index.shape[0] + self.ahead.shape[-1] + self.feedforward.shape[-1]


def feature_table(tube: Any, dt: float, num_steps: int, state_names: Sequence[str],
                  lookahead: Sequence[float] = (), rate_scale: Sequence[float] | None = None,
                  feedforward=None) -> FeatureTable:
    """The table of `tube_features` for `tube` sampled every `dt` seconds for `num_steps` steps.

    state_names: the env's state, in order (the tube's variables are found in it by name).
    lookahead: times ahead d > 0 (seconds, rounded to steps, clipped at the horizon) for the
    centre's move (c(t + d) - c(t)) / h(t). rate_scale: per tube dimension, divides the centre's
    rate (default 1; the task passes the networks' state scale of those variables).
    """
    index = state_indices(tube.variables, state_names)
    K = int(num_steps)
    c, h, rate = tube_table(tube, float(dt), K)
    h = np.maximum(h, 1e-6)
    scale = np.ones(index.shape[0], np.float32) if rate_scale is None else np.asarray(rate_scale, np.float32)
    if scale.shape != index.shape:
        raise ValueError(f"rate_scale must have one entry per tube variable {tuple(tube.variables)}, "
                         f"got {list(np.atleast_1d(scale))}")
    ahead = []
    for d in lookahead:
        if not float(d) > 0:
            raise ValueError(f"tube lookahead: each entry is a time ahead in seconds > 0, got {d}")
        j = np.minimum(np.arange(K + 1) + int(round(float(d) / float(dt))), K)
        ahead.append((c[j] - c) / h)
    ahead = np.concatenate(ahead, -1) if ahead else np.zeros((K + 1, 0), np.float32)
    ff = np.zeros((K + 1, 0), np.float32) if feedforward is None else np.asarray(feedforward, np.float32)
    if ff.shape[0] != K + 1:
        raise ValueError(f"feedforward needs {K + 1} rows (one per step), got {ff.shape[0]}")
    return FeatureTable(index, c, h, rate / scale, ahead.astype(np.float32), float(dt), K, ff)


def feature_step(table: FeatureTable, t):
    """The table row of time t (seconds): round(t / dt), clipped to [0, num_steps]; jnp int32."""
    k = jnp.round(jnp.asarray(t, jnp.float32) / np.float32(table.dt)).astype(jnp.int32)
    return jnp.clip(k, 0, table.num_steps)


def tube_features(table: FeatureTable, x, step):
    """The tube features of states x [..., n] (the env's state order) at steps `step` [...]
    (int; from a time t in seconds: `feature_step(table, t)`): per tube dimension i, the normalized
    tube error e_i = (x_i - c_i) / h_i (the analytic STT controller's e; |e_i| < 1 inside a rect
    tube), the centre's rate c_i' / rate_scale_i, then the centre's move ahead for each lookahead
    time, then the reference's input over its limit if the table has it; e and the move ahead
    clipped to +-10. Returns [..., table.size]; jax and numpy only, so
    an exported policy computes the same numbers from (x, t)."""
    k = jnp.clip(step, 0, table.num_steps)
    e = (x[..., table.index] - jnp.asarray(table.centre)[k]) / jnp.asarray(table.half)[k]
    parts = [jnp.clip(e, -FEATURE_CLIP, FEATURE_CLIP), jnp.asarray(table.rate)[k]]
    if table.ahead.shape[-1]:
        parts.append(jnp.clip(jnp.asarray(table.ahead)[k], -FEATURE_CLIP, FEATURE_CLIP))
    if table.feedforward.shape[-1]:
        parts.append(jnp.broadcast_to(jnp.asarray(table.feedforward)[k],
                                      e.shape[:-1] + table.feedforward.shape[-1:]))
    return jnp.concatenate(parts, axis=-1)


class TubeFeatures(Wrapper):
    """Appends `tube_features` of the state at the step's time to the observation:
    obs = [x, t / t_f, e, c' / scale, ahead, u* / u_lim]. `tube`, `lookahead`, `rate_scale`,
    `feedforward`: as in `feature_table`. Sits above the NaN guard, so it reads the repaired (finite) state."""

    def __init__(self, env: Env, tube: Any, lookahead: Sequence[float] = (),
                 rate_scale: Sequence[float] | None = None, feedforward=None):
        super().__init__(env)
        self.table = feature_table(tube, env.dt, env.num_steps, env.state_names, lookahead, rate_scale,
                                   feedforward)
        self._n = len(env.state_names)

    def _augment(self, state: State) -> State:
        x = state.obs[..., :self._n]
        # Under vmap a step shared by the batch (0 after every reset) gives one table row for all
        # environments, and XLA divides by a shared row as a multiply by its reciprocal, which
        # rounds differently. A step that depends on the state (it is 0 where x is NaN, whose
        # features are NaN anyway) keeps one row per environment: the same division everywhere.
        step = jnp.where(jnp.isnan(x[..., 0]), 0, state.info["step"])
        f = tube_features(self.table, x, step)
        return state.replace(obs=jnp.concatenate([state.obs, f.astype(state.obs.dtype)], axis=-1))

    def reset(self, rng):
        """The wrapped reset(rng), its observation with the tube features at its start step."""
        return self._augment(self.env.reset(rng))

    def step(self, state, action):
        # The wrapped env gets its own observation back (the NaN guard below selects between it
        # and the stepped one, which must have its width).
        """The wrapped step(state, action) (on the wrapped observation), its features appended."""
        inner = state.replace(obs=state.obs[..., :self.env.observation_size])
        return self._augment(self.env.step(inner, action))

    @property
    def observation_size(self) -> int:
        """The wrapped observation size plus the table's features."""
        return self.env.observation_size + self.table.size


# The wrappers that append to the observation, by the name of their part. Each one's `_augment`
# reads only state.obs (what the wrappers under it made) and info["step"], so the observation is a
# function of (x, step) and `observation` rebuilds it with the wrappers' own code; an exported
# policy (stt_rl.export) is built on that. A new observation part goes here, with its data in
# stt_rl.export's policy files.
OBSERVATION_PARTS = {"time": TimeAugmentation, "tube_features": TubeFeatures}


def observation_parts(env: Env) -> list[tuple[str, int, Any]]:
    """The parts of `env`'s observation in order: ("state", n, the bare env), then (name, size,
    wrapper) for each wrapper of OBSERVATION_PARTS in the stack, innermost first. A wrapper that
    widens the observation but is not one of them is a ValueError naming it."""
    stack = [env]
    while hasattr(stack[-1], "env"):
        stack.append(stack[-1].env)
    n = len(env.state_names)
    if stack[-1].observation_size != n:
        raise ValueError(f"{type(stack[-1]).__name__}: its observation ({stack[-1].observation_size}) "
                         f"is not the physical state ({n})")
    parts = [("state", n, stack[-1])]
    kinds = {cls: name for name, cls in OBSERVATION_PARTS.items()}
    for w in reversed(stack[:-1]):
        size = int(w.observation_size) - int(w.env.observation_size)
        name = next((k for cls, k in kinds.items() if type(w) is cls), None)
        if name is None and size:
            raise ValueError(f"{type(w).__name__} appends {size} entries to the observation but is not "
                             f"in envs.aids.OBSERVATION_PARTS: an exported policy could not rebuild them")
        if name is not None:
            parts.append((name, size, w))
    return parts


def observation(env: Env):
    """obs(x, step): `env`'s observation of physical states x [..., n] at steps `step` [...] (int),
    as its wrappers build it (`observation_parts`, each part by the wrapper's own code)."""
    parts = observation_parts(env)[1:]

    def obs(x, step):
        x = jnp.asarray(x, jnp.float32)
        step = jnp.broadcast_to(jnp.asarray(step, jnp.int32), x.shape[:-1])
        zero = jnp.zeros(x.shape[:-1], jnp.float32)
        state = State(pipeline_state=None, obs=x, reward=zero, done=zero, metrics={}, info={"step": step})
        for _, _, w in parts:
            state = w._augment(state)
        return state.obs

    return obs


def reference_arrays(tube: Any, state_names: Sequence[str], dt: float, num_steps: int, input_set=None):
    """The planned reference a tube carries (``tube.meta["reference"]``, ``stt_rl.plan``) at the
    steps k = 0..num_steps of period dt: (states [K + 1, n] in `state_names` order, inputs over
    their limit [K + 1, m], the last step's repeated; None without `input_set`), linearly
    interpolated in time; or None when the tube has no reference or its states are not these."""
    ref = (getattr(tube, "meta", None) or {}).get("reference")
    if not isinstance(ref, dict) or "states" not in ref or "state_names" not in ref:
        return None
    names = list(ref["state_names"])
    if sorted(names) != sorted(state_names):
        return None
    t_ref = np.asarray(ref["t"], np.float64)
    X = np.asarray(ref["states"], np.float64)[:, [names.index(v) for v in state_names]]
    t = np.minimum(np.arange(int(num_steps) + 1) * float(dt), t_ref[-1])
    states = np.stack([np.interp(t, t_ref, X[:, i]) for i in range(X.shape[1])], -1).astype(np.float32)
    inputs = None
    if input_set is not None and ref.get("inputs"):
        U = np.asarray(ref["inputs"], np.float64)
        U = np.concatenate([U, U[-1:]], 0)
        if input_set.kind == "ball":
            U = U / float(input_set.radius)
        else:
            lo, hi = np.asarray(input_set.low), np.asarray(input_set.high)
            U = (U - 0.5 * (hi + lo)) / (0.5 * (hi - lo))
        inputs = np.stack([np.interp(t, t_ref, U[:, j]) for j in range(U.shape[1])], -1).astype(np.float32)
    return states, inputs


class Tracker(NamedTuple):
    """The planned reference's tracker at the env steps k = 0..K (float32 numpy): states x*
    [K + 1, n], physical inputs u* [K + 1, m] and TVLQR gains K [K + 1, m, n] (the last
    step's repeated), for u = u*(k) - K(k) (x - x*(k))."""

    states: np.ndarray
    inputs: np.ndarray
    gains: np.ndarray


def reference_tracker(tube: Any, state_names: Sequence[str], dt: float, num_steps: int) -> Tracker | None:
    """The tracker of the planned reference a tube carries (``tube.meta["reference"]`` with its
    ``gains``, ``stt_rl.plan``) at the steps of period dt, or None when it has none (a tube
    planned before the gains were recorded, the MILP's tube) or its states are not these."""
    ref = (getattr(tube, "meta", None) or {}).get("reference")
    if not isinstance(ref, dict) or not ref.get("gains") or not ref.get("inputs"):
        return None
    got = reference_arrays(tube, state_names, dt, num_steps)
    if got is None:
        return None
    names = list(ref["state_names"])
    order = [names.index(v) for v in state_names]
    t_ref = np.asarray(ref["t"], np.float64)
    U = np.asarray(ref["inputs"], np.float64)
    G = np.asarray(ref["gains"], np.float64)[:, :, order]
    if G.shape[:2] != U.shape or U.shape[0] + 1 != t_ref.shape[0]:
        return None
    t = np.minimum(np.arange(int(num_steps) + 1) * float(dt), t_ref[-1])
    U = np.concatenate([U, U[-1:]], 0)
    inputs = np.stack([np.interp(t, t_ref, U[:, j]) for j in range(U.shape[1])], -1)
    j = np.clip(np.round(t / max(float(t_ref[1] - t_ref[0]), 1e-12)).astype(int), 0, G.shape[0] - 1)
    return Tracker(got[0], inputs.astype(np.float32), G[j].astype(np.float32))


def tracked_input(tracker: Tracker, input_set: Any, x, step, action):
    """u = sat(sat(u*(k) - K(k) (x - x*(k))) + u_pi) of states x [..., n] at steps `step` [...]
    (clipped to [0, K]) for policy actions [..., m] in [-1, 1]^m: the tracker's input saturated
    onto the input set, plus the action's own input about the set's centre (``to_physical``
    less the centre), saturated again. The policy learns a correction to the tracker; a zero
    action is the tracker itself, and any action keeps the input inside the set."""
    k = jnp.clip(step, 0, tracker.states.shape[0] - 1)
    e = x - jnp.asarray(tracker.states)[k]
    u_fb = jnp.asarray(tracker.inputs)[k] - jnp.einsum("...mn,...n->...m", jnp.asarray(tracker.gains)[k], e)
    centre = input_set.to_physical(jnp.zeros(action.shape[-1:], jnp.float32))
    return input_set.saturate(input_set.saturate(u_fb) + input_set.to_physical(action) - centre)


class ReferenceFeedback(Wrapper):
    """The policy acts as a correction to the planned reference's tracker (residual policy
    learning, Silver et al. 2018; Johannink et al. 2019): each step applies
    ``tracked_input(tracker, ...)`` of the state and step, so a zero action flies the reference
    with its TVLQR (whose closed loop from the initial set the tube was built around) and the
    agent learns what that linear tracker misses. Wraps the physical env, in training and in
    evaluation alike (it is part of the controller; an exported policy applies it too)."""

    def __init__(self, env: Env, tracker: Tracker):
        super().__init__(env)
        n, m = len(env.state_names), int(env.action_size)
        K = int(env.num_steps)
        if tracker.states.shape != (K + 1, n) or tracker.gains.shape != (K + 1, m, n):
            raise ValueError(f"reference feedback: the tracker is for {tracker.gains.shape[1:]} (m, n) over "
                             f"{tracker.states.shape[0] - 1} steps; the env has ({m}, {n}) over {K}")
        self.tracker = tracker
        self._n = n

    def input_of(self, x, step, action):
        """The physical input that `action` at state x and step `step` applies."""
        return tracked_input(self.tracker, self.env.input_limit, x, step, action)

    def step(self, state, action):
        """The wrapped step with the action that maps onto ``input_of(x, step, action)``."""
        u = self.input_of(state.obs[..., :self._n], state.info["step"], jnp.asarray(action, jnp.float32))
        return self.env.step(state, self.env.input_limit.to_action(u))


class TubeStarts(Wrapper):
    """Training starts along the tube: reference state initialization (Peng et al., DeepMimic 2018).

    With probability `prob` a reset starts the episode at a random step k0 in [1, num_steps - 1]
    (so at t0 = k0 dt, shorter by k0 steps) with the tube's variables drawn uniformly inside the
    tube at t0, shrunk about its centre by `shrink` (rect: the box's half-widths; ball: the
    radius); the other state variables keep their draw from the initial set. Otherwise the reset is
    the usual one (k0 = 0, x0 in the initial set). Every trajectory that stays in the tube satisfies
    the spec, so these are states a satisfying run passes through: the agent sees the late phases
    of the task from the first episodes on, instead of only after it has learnt the early ones.
    With `rates`, the rate of each tube variable v (the state variable named v_dot, e.g. the
    cart-pole's x_dot and theta_dot) starts at the tube centre's rate c_v'(t0) instead, as reference
    state initialization sets the whole state: a pendulum started half-way up its swing then has
    the swing's speed. `window` = (a, b) seconds draws t0 in [a, b] instead of over the whole
    horizon, to practise one phase (a swing-up) more. With `reference` [num_steps + 1, n] (the
    tube's planned reference at the steps, ``reference_arrays``) the other state variables start at
    the reference's values at t0, jittered uniformly within `shrink` x the initial set's
    half-width: a start mid-manoeuvre has the manoeuvre's velocities and heading. Training only:
    evaluation starts from the initial set. Wraps the physical env (below the reward); the state
    pytree is unchanged.
    """

    def __init__(self, env: Env, tube: Any, prob: float, shrink: float = 0.5, rates: bool = False,
                 window: Sequence[float] = (), reference=None):
        super().__init__(env)
        if not 0.0 <= float(prob) <= 1.0:
            raise ValueError(f"tube_starts (a probability) must be in [0, 1], got {prob}")
        if not 0.0 <= float(shrink) <= 1.0:
            raise ValueError(f"tube_starts_shrink must be in [0, 1], got {shrink}")
        names = tuple(env.state_names)
        self._idx = state_indices(tube.variables, names)
        self.tube, self.prob, self.shrink = tube, float(prob), float(shrink)
        K = int(env.num_steps)  # starts at k0 <= K - 1
        c, h, rate = tube_table(tube, env.dt, K)
        self._centre, self._half = c[:K], h[:K]
        self._k_range = (1, max(K, 2))  # k0 in [lo, hi)
        if len(window):
            if len(window) != 2 or not 0.0 <= float(window[0]) < float(window[1]):
                raise ValueError(f"tube_starts_window must be [a, b] seconds with 0 <= a < b, got {list(window)}")
            lo = max(1, int(math.ceil(float(window[0]) / float(env.dt) - 1e-9)))
            hi = min(K - 1, int(math.floor(float(window[1]) / float(env.dt) + 1e-9)))
            if hi < lo:
                raise ValueError(f"tube_starts_window {list(window)} holds no step in [dt, t_f - dt]")
            self._k_range = (lo, hi + 1)
        dims = [i for i, v in enumerate(tube.variables) if f"{v}_dot" in names]
        if rates and not dims:
            raise ValueError(f"tube_starts_rates: the state {names} has no rate variable (named v_dot) "
                             f"of the tube's variables {tuple(tube.variables)}")
        rate_names = [f"{tube.variables[i]}_dot" for i in dims] if rates else []
        self._rate_idx = state_indices(rate_names, names)
        self._rate = rate[:K][:, dims] if rates else np.zeros((K, 0), np.float32)
        self._other = np.asarray([i for i in range(len(names)) if i not in set(self._idx.tolist())
                                  and i not in set(self._rate_idx.tolist())], np.int32)
        self._ref = None
        if reference is not None:
            ref = np.asarray(reference, np.float32)
            if ref.shape != (K + 1, len(names)):
                raise ValueError(f"tube_starts reference must be [{K + 1}, {len(names)}], got {list(ref.shape)}")
            lo = np.asarray([min(env.initial[v]) for v in names], np.float32)
            hi = np.asarray([max(env.initial[v]) for v in names], np.float32)
            self._ref = ref[:K][:, self._other]
            self._jitter = (0.5 * self.shrink * (hi - lo))[self._other]

    def reset(self, rng):
        """A reset from rng: with probability prob at a random step inside the tube, else the wrapped one."""
        rng = raw_key(rng)
        rng, k_use, k_step, k_x = jax.random.split(rng, 4)
        state = self.env.reset(rng)
        K = self._centre.shape[0]
        k0 = jax.random.randint(k_step, (), *self._k_range)
        use = (jax.random.uniform(k_use) < self.prob) & (K > 1)
        c, h = jnp.asarray(self._centre)[k0], jnp.asarray(self._half)[k0]
        d = self._idx.shape[0]
        if self.tube.shape == "rect":
            z = c + self.shrink * h * jax.random.uniform(k_x, (d,), jnp.float32, -1.0, 1.0)
        else:  # uniform in the ball of radius shrink * r(t0)
            k_dir, k_rad = jax.random.split(k_x)
            v = jax.random.normal(k_dir, (d,), jnp.float32)
            v = v / jnp.maximum(jnp.linalg.norm(v), 1e-12)
            z = c + self.shrink * h * jax.random.uniform(k_rad) ** (1.0 / d) * v
        x = state.obs.at[self._idx].set(z)
        if self._rate_idx.size:
            x = x.at[self._rate_idx].set(jnp.asarray(self._rate)[k0])
        if self._ref is not None and self._other.size:
            k_j = jax.random.fold_in(k_x, 1)
            jit = self._jitter * jax.random.uniform(k_j, self._other.shape, jnp.float32, -1.0, 1.0)
            x = x.at[self._other].set(jnp.asarray(self._ref)[k0] + jit)
        started = self.env.replace_physical_state(state, x)
        info = dict(started.info)
        info["step"] = k0.astype(state.info["step"].dtype)
        started = started.replace(info=info)
        return select(use, started, state)


class TrainingEpisodeLimit(Wrapper):
    """Ends an episode after `max_steps` steps of its own (from its start, wherever in time that
    is) as a truncation: done = 1, info["truncation"] = 1, so the trainer bootstraps from V(x, t)
    there (partial-episode bootstrapping, Pardo et al. 2018). With the time in the observation the
    values are still those of the full-horizon task; the episodes are only shorter, so with
    `TubeStarts` the agent sees many more start times and far less of a failed episode's tail.
    """

    def __init__(self, env: Env, max_steps: int):
        super().__init__(env)
        if int(max_steps) != max_steps or max_steps < 1:
            raise ValueError(f"training episode limit must be an integer >= 1 steps, got {max_steps!r}")
        self.max_steps = int(max_steps)

    def reset(self, rng):
        """The wrapped reset(rng) with the episode's age (info['age']) at 0."""
        state = self.env.reset(rng)
        state.info["age"] = jnp.zeros((), jnp.int32)
        return state

    def step(self, state, action):
        """The wrapped step(state, action), truncated when the episode's age reaches max_steps."""
        new = self.env.step(state, action)
        age = state.info["age"] + 1
        cut = (age >= self.max_steps) & (new.done <= 0)
        info = dict(new.info)
        info["age"] = age
        info["truncation"] = jnp.where(cut, 1.0, new.info["truncation"]).astype(new.reward.dtype)
        return new.replace(done=jnp.where(cut, jnp.ones_like(new.done), new.done), info=info)


class ActionRepeat(Wrapper):
    """Holds each action for `repeat` env steps: a controller with sampling period repeat * dt.

    One `step` takes `repeat` steps of the wrapped env with the same action and returns the last
    state, with the rewards of the steps summed. After a step that ends the episode (done) the
    remaining ones are skipped: the state, done and truncation are those of that step. The signal
    the STL monitor judges is still the wrapped env's, sampled every dt (the evaluator holds the
    action the same way, `stt_rl.evaluator.rollout(action_repeat=...)`). The trainer reads
    `env.action_repeat` to count env steps.
    """

    def __init__(self, env: Env, repeat: int):
        super().__init__(env)
        if int(repeat) != repeat or repeat < 1:
            raise ValueError(f"action repeat must be an integer >= 1, got {repeat!r}")
        self.action_repeat = int(repeat)

    def step(self, state, action):
        """`repeat` wrapped steps of `state` with `action` held, their rewards summed."""
        new = self.env.step(state, action)
        total, ended = new.reward, new.done > 0
        for _ in range(self.action_repeat - 1):  # unrolled: XLA fuses the steps
            nxt = self.env.step(new, action)
            total = total + jnp.where(ended, 0.0, nxt.reward).astype(total.dtype)
            new = select(ended, new, nxt)
            ended = ended | (nxt.done > 0)
        return new.replace(reward=total)
