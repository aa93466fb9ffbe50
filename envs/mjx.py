"""MJX backends: the MJCF models in assets/, stepped with `mujoco.mjx`, mapped onto the same state.

`MjxEnv` is a `DynamicsEnv` whose pipeline state is an `mjx.Data`. Per model, three small maps:
state -> (qpos, qvel) at reset, Data -> state after a step, and the physical input u -> ctrl.
The MuJoCo timestep is dt / substeps; config overrides of the model parameters (masses, inertia,
half-length, gravity, input bounds) are written into the MjModel before `mjx.put_model`.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from envs import cartpole, spacecraft, turtlebot
from envs.base import DynamicsEnv


def load_model(name: str) -> mujoco.MjModel:
    from envs import assets_dir
    return mujoco.MjModel.from_xml_path(str(assets_dir() / f"{name}.xml"))


class MjxEnv(DynamicsEnv):
    """A MuJoCo model stepped `substeps` times per env step with ctrl held."""

    def __init__(self, mj_model: mujoco.MjModel, *, substeps: int, to_qpos_qvel, to_state, from_state,
                 to_ctrl, **kw):
        super().__init__(backend="mjx", **kw)
        mj_model.opt.timestep = self.dt / substeps
        self.mj_model = mj_model
        self.substeps = int(substeps)
        self.model = mjx.put_model(mj_model)
        self._to_qpos_qvel, self._to_state, self._from_state, self._to_ctrl = (
            to_qpos_qvel, to_state, from_state, to_ctrl)

    def init_pipeline(self, x0):
        qpos, qvel = self._to_qpos_qvel(x0)
        data = mjx.make_data(self.model).replace(qpos=qpos, qvel=qvel)
        return mjx.forward(self.model, data)

    def pipeline_step(self, data, u):
        data = data.replace(ctrl=self._to_ctrl(u))

        def body(d, _):
            return mjx.step(self.model, d), None

        return jax.lax.scan(body, data, None, length=self.substeps)[0]

    def physical_state(self, data):
        return self._to_state(data, None)

    def step(self, state, action):
        u = self.input_set.to_physical(action)
        data = self.pipeline_step(state.pipeline_state, u)
        info = dict(state.info)
        info["u"] = u
        info["step"] = state.info["step"] + 1
        zero = jnp.zeros_like(state.reward)
        obs = self._to_state(data, state.obs[..., :self.n_state])
        return state.replace(pipeline_state=data, obs=obs, reward=zero, done=zero, info=info)

    def with_physical_state(self, data, x):
        qpos, qvel = self._from_state(data, x)
        return mjx.forward(self.model, data.replace(qpos=qpos, qvel=qvel))

    def replace_physical_state(self, state, x):
        data = self.with_physical_state(state.pipeline_state, x)
        return state.replace(pipeline_state=data, obs=x)


# -- cart-pole --------------------------------------------------------------------------------

def _cartpole(cfg):
    m = load_model("cartpole")
    cart, pole = m.body("cart").id, m.body("pole").id
    m.body_mass[cart] = cfg.m_c
    m.body_mass[pole] = cfg.m_p
    m.body_ipos[pole] = [0.0, 0.0, cfg.l]
    i_c = cfg.m_p * (2 * cfg.l) ** 2 / 12.0  # uniform rod about its centre
    m.body_inertia[pole] = [i_c, i_c, 1e-6]
    m.opt.gravity[:] = [0.0, 0.0, -cfg.g]
    m.actuator_ctrlrange[0] = [-cfg.f_max, cfg.f_max]
    return MjxEnv(
        m, substeps=cfg.substeps or cartpole.DEFAULT_SUBSTEPS["mjx"],
        to_qpos_qvel=lambda x: (x[jnp.array([0, 2])], x[jnp.array([1, 3])]),
        to_state=lambda d, prev: jnp.stack([d.qpos[0], d.qvel[0], d.qpos[1], d.qvel[1]]),
        from_state=lambda d, x: (x[jnp.array([0, 2])], x[jnp.array([1, 3])]),
        to_ctrl=lambda u: u,
        name="cartpole", state_names=cartpole.STATE_NAMES, input_set=cartpole.input_set(cfg),
        dt=cfg.dt, horizon=cfg.horizon, initial=cfg.initial)


# -- spacecraft -------------------------------------------------------------------------------

def _spacecraft(cfg):
    m = load_model("spacecraft")
    m.body_inertia[m.body("spacecraft").id] = np.asarray(cfg.J, np.float64)
    m.actuator_ctrlrange[:] = [-cfg.u_max, cfg.u_max]
    q0 = jnp.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
    return MjxEnv(
        m, substeps=cfg.substeps or spacecraft.DEFAULT_SUBSTEPS["mjx"],
        to_qpos_qvel=lambda w: (q0, jnp.concatenate([jnp.zeros(3), w])),
        to_state=lambda d, prev: d.qvel[3:6],  # free-joint angular velocity is body-frame
        from_state=lambda d, w: (d.qpos, d.qvel.at[3:6].set(w)),
        to_ctrl=lambda u: u,
        name="spacecraft", state_names=spacecraft.STATE_NAMES, input_set=spacecraft.input_set(cfg),
        dt=cfg.dt, horizon=cfg.horizon, initial=cfg.initial)


# -- turtlebot --------------------------------------------------------------------------------

def _turtlebot(cfg):
    m = load_model("turtlebot")
    radius = float(m.geom("wheel_left").size[0])
    track = float(m.body("wheel_left").pos[1] - m.body("wheel_right").pos[1])
    # (x, y, theta) are the planar joints root_x, root_y and root_yaw (theta unwrapped like the
    # analytic model's); root_z carries the wheels' load, the rest are the wheel angles.
    ix, iy, ith = (int(m.joint(j).qposadr[0]) for j in ("root_x", "root_y", "root_yaw"))
    wheel_max = (cfg.v_max + cfg.omega_max * track / 2) / radius
    m.actuator_ctrlrange[:] = [-wheel_max, wheel_max]

    def put(qpos, x):
        return qpos.at[ix].set(x[0]).at[iy].set(x[1]).at[ith].set(x[2])

    def to_qpos_qvel(x):
        return put(jnp.zeros(m.nq), x), jnp.zeros(m.nv)

    def to_state(d, prev):
        return jnp.stack([d.qpos[ix], d.qpos[iy], d.qpos[ith]])

    def from_state(d, x):
        return put(d.qpos, x), d.qvel

    def to_ctrl(u):
        v, om = u[0], u[1]
        # Differential drive: wheel rim speeds v -+ omega b / 2, over the radius (left first).
        return jnp.stack([(v - om * track / 2) / radius, (v + om * track / 2) / radius])

    env = MjxEnv(
        m, substeps=cfg.substeps or turtlebot.DEFAULT_SUBSTEPS["mjx"],
        to_qpos_qvel=to_qpos_qvel, to_state=to_state, from_state=from_state, to_ctrl=to_ctrl,
        name="turtlebot", state_names=turtlebot.STATE_NAMES, input_set=turtlebot.input_set(cfg),
        dt=cfg.dt, horizon=cfg.horizon, initial=cfg.initial)
    env.wheel_radius, env.track = radius, track
    return env


_FACTORIES = {"cartpole": _cartpole, "spacecraft": _spacecraft, "turtlebot": _turtlebot}


def make_mjx(name: str, cfg) -> MjxEnv:
    return _FACTORIES[name](cfg)
