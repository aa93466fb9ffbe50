"""MJX backends: any MJCF model stepped with `mujoco.mjx`, its joints mapped onto a named state.

    env = envs.mjx.from_mjcf("arm.xml", state=["shoulder", "elbow"], dt=0.02, horizon=5.0,
                             initial={"shoulder": (-0.1, 0.1), "elbow": (0, 0),
                                      "shoulder_dot": (0, 0), "elbow_dot": (0, 0)})
    env.state_names   # ("shoulder", "elbow", "shoulder_dot", "elbow_dot")
    env.input_set     # BoxInput from the actuators' ctrlrange

`MjxEnv` is a `DynamicsEnv` whose pipeline state is an `mjx.Data`. Its physical state x is a list
of joint coordinates (`StateMap`): at reset the model's reference pose `qpos0` and zero velocities
with x written in; after a step, x read back from (qpos, qvel). The physical input u is written to
the actuators' ctrl, held for `substeps` MuJoCo steps of dt / substeps. The built-in cart-pole,
spacecraft and turtlebot are `from_mjcf` over assets/, with their config's model parameters
(masses, inertia, half-length, gravity, input bounds) written into the MjModel first.
"""
from __future__ import annotations

import copy
import dataclasses
import functools
import os
import re
from typing import Any, Callable, Mapping, Sequence

from envs import _quiet  # noqa: F401  (first: imports MJX without its warp probe's two lines)

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from envs import assets_dir
from envs import cartpole as _cartpole
from envs import spacecraft as _spacecraft
from envs import turtlebot as _turtlebot
from envs.base import DynamicsEnv
from envs.inputs import BoxInput

__all__ = ["MjxEnv", "StateMap", "ChassisMap", "from_mjcf", "load_model", "state_map", "cartpole", "spacecraft",
           "turtlebot"]

_JOINT_KIND = {int(mujoco.mjtJoint.mjJNT_FREE): "free", int(mujoco.mjtJoint.mjJNT_BALL): "ball",
               int(mujoco.mjtJoint.mjJNT_SLIDE): "slide", int(mujoco.mjtJoint.mjJNT_HINGE): "hinge"}
_QUANTITY = re.compile(r"^(?P<joint>.+?)(?:\.(?P<kind>pos|vel))?(?:\[(?P<i>\d+)\])?$")


def load_model(name: str) -> mujoco.MjModel:
    """The built-in MJCF model `name` (assets/<name>.xml, found through `envs.assets_dir`)."""
    return mujoco.MjModel.from_xml_path(str(assets_dir() / f"{name}.xml"))


@dataclasses.dataclass(frozen=True)
class StateMap:
    """Where each state variable lives: `index[i]` into concat(qpos, qvel) (an index >= nq is a
    velocity); `names` the variables' names, in state order."""

    names: tuple[str, ...]
    index: tuple[int, ...]
    nq: int

    def read(self, qpos, qvel):
        """x from the MuJoCo coordinates."""
        return jnp.concatenate([qpos, qvel])[np.asarray(self.index)]

    def write(self, qpos, qvel, x):
        """(qpos, qvel) with the state's coordinates set to x, the others kept."""
        idx = np.asarray(self.index)
        pos, vel = np.flatnonzero(idx < self.nq), np.flatnonzero(idx >= self.nq)
        if pos.size:
            qpos = qpos.at[idx[pos]].set(x[pos])
        if vel.size:
            qvel = qvel.at[idx[vel] - self.nq].set(x[vel])
        return qpos, qvel


def _joint_names(m: mujoco.MjModel, kind: str = "joint") -> list[str]:
    obj, count = {"joint": (mujoco.mjtObj.mjOBJ_JOINT, m.njnt),
                  "actuator": (mujoco.mjtObj.mjOBJ_ACTUATOR, m.nu)}[kind]
    return [mujoco.mj_id2name(m, obj, i) or f"#{i}" for i in range(count)]


def _coordinate(m: mujoco.MjModel, text: str) -> int:
    """The index into concat(qpos, qvel) of a joint coordinate: "j" or "j.pos" (its position),
    "j.vel" (its velocity), with "[i]" for a joint of several coordinates (free, ball)."""
    joints = _joint_names(m)
    if text in joints:
        joint, kind, i = text, "pos", None
    else:
        g = _QUANTITY.match(text)
        if g is None or g["joint"] not in joints:
            raise ValueError(f"state {text!r}: the model has no joint {text if g is None else g['joint']!r}; "
                             f"its joints: {', '.join(joints)}")
        joint, kind, i = g["joint"], g["kind"] or "pos", (int(g["i"]) if g["i"] is not None else None)
    j = m.joint(joint)
    jtype = _JOINT_KIND[int(m.jnt_type[j.id])]
    width = {"free": (7, 6), "ball": (4, 3)}.get(jtype, (1, 1))[kind == "vel"]
    if i is None and width > 1:
        raise ValueError(f"state {text!r}: {joint!r} is a {jtype} joint with {width} {kind} "
                         f"coordinates; name one, e.g. '{joint}.{kind}[0]'")
    i = i or 0
    if i >= width:
        raise ValueError(f"state {text!r}: {joint!r} has {width} {kind} coordinates (0..{width - 1})")
    if kind == "pos":
        return int(m.jnt_qposadr[j.id]) + i
    return m.nq + int(m.jnt_dofadr[j.id]) + i


def state_map(m: mujoco.MjModel, state: Sequence[str] | Mapping[str, str], *,
              velocities: bool = True) -> StateMap:
    """The `StateMap` of `state` on model `m`.

    `state` is a list of joint names (hinge or slide): the state is their positions, then (with
    `velocities`) their velocities, named `<joint>` and `<joint>_dot`. Or a mapping
    {variable: coordinate} that names each variable and its order, a coordinate being "joint" or
    "joint.pos" (its position), "joint.vel" (its velocity), and "joint.vel[i]" for the i-th
    coordinate of a free or ball joint (a free joint's vel[3:6] is its body-frame angular velocity).
    """
    if isinstance(state, str) or not state:
        raise ValueError(f"state: expected a non-empty list of joint names or a mapping, got {state!r}")
    if isinstance(state, Mapping):
        items = [(str(k), str(v)) for k, v in state.items()]
    else:
        joints = [str(j) for j in state]
        items = [(j, j) for j in joints]
        if velocities:
            items += [(f"{j}_dot", f"{j}.vel") for j in joints]
    index = [_coordinate(m, q) for _, q in items]
    dup = sorted({q for (_, q), i in zip(items, index) if index.count(i) > 1})
    if dup:
        raise ValueError(f"state: {dup} name the same coordinate twice")
    return StateMap(tuple(n for n, _ in items), tuple(index), int(m.nq))


def _actuators(m: mujoco.MjModel, inputs: Sequence[str] | None) -> list[int]:
    names = _joint_names(m, "actuator")
    if inputs is None:
        return list(range(m.nu))
    missing = [a for a in inputs if a not in names]
    if missing:
        raise ValueError(f"inputs: the model has no actuator {missing}; its actuators: {', '.join(names)}")
    return [names.index(a) for a in inputs]


def ctrlrange_box(m: mujoco.MjModel, actuators: Sequence[int]) -> BoxInput:
    """The input set of `actuators`: the box of their ctrlrange (each must be ctrl-limited)."""
    names = _joint_names(m, "actuator")
    free = [names[i] for i in actuators if not m.actuator_ctrllimited[i]]
    if free:
        raise ValueError(f"inputs: actuators {free} have no ctrlrange; set ctrlrange (ctrllimited) in "
                         "the MJCF, or pass input_set=")
    lo, hi = m.actuator_ctrlrange[np.asarray(actuators, int)].T
    return BoxInput(tuple(lo), tuple(hi))


class MjxEnv(DynamicsEnv):
    """A MuJoCo model stepped `substeps` times per env step with ctrl held; the state through
    `state` (a StateMap), the input through `to_ctrl` (u [m] -> ctrl [nu])."""

    def __init__(self, mj_model: mujoco.MjModel, *, substeps: int, state: StateMap,
                 to_ctrl: Callable, camera: Any = None, **kw):
        super().__init__(backend="mjx", state_names=state.names, **kw)
        if int(substeps) < 1:
            raise ValueError(f"substeps must be >= 1, got {substeps}")
        mj_model.opt.timestep = self.dt / int(substeps)
        self.mj_model = mj_model
        self.substeps = int(substeps)
        self.state_map = state
        self.camera = camera  # for stt_rl.render: a camera name, or free-camera settings, or None
        self.model = mjx.put_model(mj_model)
        self._to_ctrl = to_ctrl

    def init_pipeline(self, x0):
        qpos, qvel = self.state_map.write(jnp.asarray(self.mj_model.qpos0, jnp.float32),
                                          jnp.zeros(self.mj_model.nv, jnp.float32), x0)
        data = mjx.make_data(self.model).replace(qpos=qpos, qvel=qvel)
        return mjx.forward(self.model, data)

    def pipeline_step(self, data, u):
        data = data.replace(ctrl=self._to_ctrl(u))

        def body(d, _):
            return mjx.step(self.model, d), None

        return jax.lax.scan(body, data, None, length=self.substeps)[0]

    def physical_state(self, data):
        return self.state_map.read(data.qpos, data.qvel)

    def with_physical_state(self, data, x):
        qpos, qvel = self.state_map.write(data.qpos, data.qvel, x)
        return mjx.forward(self.model, data.replace(qpos=qpos, qvel=qvel))

    def replace_physical_state(self, state, x):
        data = self.with_physical_state(state.pipeline_state, x)
        return state.replace(pipeline_state=data, obs=x)


def from_mjcf(model: str | os.PathLike | mujoco.MjModel, *, state: Sequence[str] | Mapping[str, str],
              horizon: float, initial: Mapping[str, Sequence[float]], dt: float | None = None,
              inputs: Sequence[str] | None = None, substeps: int = 1, velocities: bool = True,
              input_set: Any = None, to_ctrl: Callable | None = None, name: str | None = None,
              camera: Any = None) -> MjxEnv:
    """An MJX `DynamicsEnv` over any MJCF model.

    model: an MJCF file path, or an `mujoco.MjModel` (copied; edit its parameters before).
    state: joint names -> their positions then velocities (see `state_map`), or {variable: coordinate}.
    horizon, initial: t_f in seconds and the initial box {variable: (lo, hi)} over the whole state.
    dt: seconds per env step (default: the model's timestep times `substeps`); MuJoCo steps
      `substeps` times per env step at dt / substeps, with the model's own integrator.
    inputs: actuator names, the input u in that order (default: every actuator); the input set is
      the box of their ctrlrange unless `input_set` (e.g. a `BallInput`) is given, and `to_ctrl`
      (u -> ctrl [nu]) replaces the default map (u into those actuators' ctrl, 0 elsewhere).
    name: the env's name (default: the model's); camera: how `stt_rl.render` films it (a camera
      name of the model, or {"lookat", "distance", "azimuth", "elevation"}; default: a free camera
      over the whole model).
    """
    if isinstance(model, mujoco.MjModel):
        m = copy.deepcopy(model)
    else:
        path = os.fspath(model)
        if not os.path.isfile(path):
            raise FileNotFoundError(f"MJCF file not found: {path}")
        try:
            m = mujoco.MjModel.from_xml_path(path)
        except ValueError as e:
            raise ValueError(f"MJCF {path}: {e}") from None
    smap = state_map(m, state, velocities=velocities)
    act = _actuators(m, inputs)
    if input_set is None:
        input_set = ctrlrange_box(m, act)
    if to_ctrl is None:
        if input_set.dim != len(act):
            raise ValueError(f"input_set has {input_set.dim} dimensions for {len(act)} actuators: pass to_ctrl=")
        if act == list(range(m.nu)):
            to_ctrl = lambda u: u  # noqa: E731
        else:
            ids = np.asarray(act, int)
            to_ctrl = lambda u: jnp.zeros(m.nu, jnp.float32).at[ids].set(u)  # noqa: E731
    if dt is None:
        dt = float(m.opt.timestep) * int(substeps)
    model_name = bytes(m.names).split(b"\0", 1)[0].decode()  # the <mujoco model="..."> name
    return MjxEnv(m, substeps=substeps, state=smap, to_ctrl=to_ctrl, camera=camera,
                  name=name or model_name or "mjcf", input_set=input_set, dt=dt, horizon=horizon,
                  initial=initial)


# -- the built-in models ------------------------------------------------------------------------

def cartpole(cfg) -> MjxEnv:
    """assets/cartpole.xml with `cfg`'s masses, half-length, gravity and force bound."""
    m = load_model("cartpole")
    cart, pole = m.body("cart").id, m.body("pole").id
    m.body_mass[cart] = cfg.m_c
    m.body_mass[pole] = cfg.m_p
    m.body_ipos[pole] = [0.0, 0.0, cfg.l]
    i_c = cfg.m_p * (2 * cfg.l) ** 2 / 12.0  # uniform rod about its centre
    m.body_inertia[pole] = [i_c, i_c, 1e-6]
    m.opt.gravity[:] = [0.0, 0.0, -cfg.g]
    m.actuator_ctrlrange[0] = [-cfg.f_max, cfg.f_max]
    names = _cartpole.STATE_NAMES  # (x, x_dot, theta, theta_dot): slider and hinge, interleaved
    return from_mjcf(m, state=dict(zip(names, ("slider", "slider.vel", "hinge", "hinge.vel"))),
                     inputs=["force"], substeps=cfg.substeps or _cartpole.DEFAULT_SUBSTEPS["mjx"],
                     name="cartpole", dt=cfg.dt, horizon=cfg.horizon, initial=cfg.initial,
                     camera=dict(lookat=(0.5, 0.0, 0.3), distance=6.5, azimuth=90.0, elevation=-10.0))


def spacecraft(cfg) -> MjxEnv:
    """assets/spacecraft.xml with `cfg`'s inertia; the torque in the ball ||u|| <= u_max."""
    m = load_model("spacecraft")
    m.body_inertia[m.body("spacecraft").id] = np.asarray(cfg.J, np.float64)
    m.actuator_ctrlrange[:] = [-cfg.u_max, cfg.u_max]
    # The free joint's rotational velocity coordinates are body-frame: (w1, w2, w3).
    state = {n: f"root.vel[{3 + i}]" for i, n in enumerate(_spacecraft.STATE_NAMES)}
    return from_mjcf(m, state=state, input_set=_spacecraft.input_set(cfg),
                     substeps=cfg.substeps or _spacecraft.DEFAULT_SUBSTEPS["mjx"], name="spacecraft",
                     dt=cfg.dt, horizon=cfg.horizon, initial=cfg.initial,
                     camera=dict(lookat=(0.0, 0.0, 0.0), distance=7.0, azimuth=135.0, elevation=-25.0))


@dataclasses.dataclass(frozen=True)
class ChassisMap:
    """The turtlebot's physical state (x, y, theta, v, omega) on its MJCF coordinates: the planar
    joints' positions, the forward speed v along the heading and the yaw rate omega; written with
    the wheels rolling (rim speeds v -+ omega b / 2), as a `StateMap` would be."""

    names: tuple[str, ...]
    pos: tuple[int, int, int]      # qpos of root_x, root_y, root_yaw
    vel: tuple[int, int, int]      # qvel of the same
    wheels: tuple[int, int]        # qvel of wheel_left, wheel_right
    radius: float
    track: float

    def read(self, qpos, qvel):
        th = qpos[self.pos[2]]
        v = jnp.cos(th) * qvel[self.vel[0]] + jnp.sin(th) * qvel[self.vel[1]]
        return jnp.stack([qpos[self.pos[0]], qpos[self.pos[1]], th, v, qvel[self.vel[2]]])

    def write(self, qpos, qvel, x):
        qpos = qpos.at[np.asarray(self.pos)].set(x[:3])
        c, s, v, om = jnp.cos(x[2]), jnp.sin(x[2]), x[3], x[4]
        half = 0.5 * self.track
        qvel = qvel.at[np.asarray(self.vel)].set(jnp.stack([v * c, v * s, om]))
        qvel = qvel.at[np.asarray(self.wheels)].set(jnp.stack([v - om * half, v + om * half]) / self.radius)
        return qpos, qvel


def _wheel_accel(m: mujoco.MjModel, radius: float) -> float:
    """The most rim acceleration the wheels give the robot driving straight: the servos' torque
    over the wheels' and the chassis' inertia, or the wheels' friction mu g, whichever is less."""
    wheel = m.body("wheel_left")
    j = m.joint("wheel_left")
    spin = float(m.body_inertia[wheel.id][1] + m.dof_armature[j.dofadr[0]])
    tau = float(np.max(np.abs(m.actuator_forcerange[0])))
    mass = float(np.sum(m.body_mass))
    torque = 2 * tau / (radius * (2 * spin / radius ** 2 + mass))
    mu = float(m.geom("wheel_left").friction[0])
    return min(torque, mu * float(np.linalg.norm(m.opt.gravity)))


def turtlebot(cfg) -> MjxEnv:
    """assets/turtlebot.xml driven as a unicycle: (v, omega) mapped onto the two wheel servos.

    Its state is (x, y, theta, v, omega): the wheels need time to spin the chassis up, so the
    speeds are state here (the analytic unicycle's are its input). ``env.planning_flow`` is the
    model the planner plans on (``envs.turtlebot.driven_unicycle_flow``: rate-limited wheel
    speeds and a turn rate capped where the wheels would skid, at a share of the limits read
    from the model), ``env.tracking_flow`` the same at the full limits, on which the reference's
    tracker is built, and ``env.tracking_inputs`` the commands that fly the reference on it
    (``stt_rl.plan.system``). The initial speeds default to zero."""
    m = load_model("turtlebot")
    radius = float(m.geom("wheel_left").size[0])
    track = float(m.body("wheel_left").pos[1] - m.body("wheel_right").pos[1])
    wheel_max = (cfg.v_max + cfg.omega_max * track / 2) / radius
    m.actuator_ctrlrange[:] = [-wheel_max, wheel_max]

    def to_ctrl(u):
        v, om = u[0], u[1]
        # Differential drive: wheel rim speeds v -+ omega b / 2, over the radius (left first).
        return jnp.stack([(v - om * track / 2) / radius, (v + om * track / 2) / radius])

    # (x, y, theta) are the planar joints root_x, root_y and root_yaw (theta unwrapped like the
    # analytic model's); root_z carries the wheels' load, the rest are the wheel angles.
    smap = ChassisMap(_turtlebot.MJX_STATE_NAMES,
                      tuple(int(m.joint(n).qposadr[0]) for n in ("root_x", "root_y", "root_yaw")),
                      tuple(int(m.joint(n).dofadr[0]) for n in ("root_x", "root_y", "root_yaw")),
                      tuple(int(m.joint(n).dofadr[0]) for n in ("wheel_left", "wheel_right")), radius, track)
    initial = {"v": (0.0, 0.0), "omega": (0.0, 0.0), **dict(cfg.initial)}
    substeps = cfg.substeps or _turtlebot.DEFAULT_SUBSTEPS["mjx"]
    env = MjxEnv(m, substeps=substeps, state=smap, to_ctrl=to_ctrl, name="turtlebot",
                 input_set=_turtlebot.input_set(cfg), dt=cfg.dt, horizon=cfg.horizon, initial=initial,
                 camera=dict(lookat=(15.0, 10.0, 0.0), distance=34.0, azimuth=90.0, elevation=-60.0))
    env.wheel_radius, env.track = radius, track
    # Its limits: the wheels' rim acceleration and the centripetal acceleration their friction
    # holds. The planner's model gets a share of each (PLAN_ACCEL_SHARE); the tracker's, all.
    env.wheel_accel = _wheel_accel(m, radius)
    env.lateral_accel = float(m.geom("wheel_left").friction[0]) * float(np.linalg.norm(m.opt.gravity))
    model = functools.partial(_turtlebot.driven_unicycle_flow, dt=cfg.dt, track=track)
    env.planning_flow = functools.partial(model, wheel_accel=PLAN_ACCEL_SHARE * env.wheel_accel,
                                          lateral_accel=PLAN_ACCEL_SHARE * env.lateral_accel)
    env.tracking_flow = functools.partial(model, wheel_accel=env.wheel_accel, lateral_accel=env.lateral_accel)
    env.tracking_inputs = _turtlebot.driven_inputs
    return env


PLAN_ACCEL_SHARE = 0.6
"""The share of the robot's accelerations (the wheels' rim acceleration, the centripetal
acceleration before a skid) the planner's model allows: the input fraction bounds the commanded
speeds, and this leaves the tracker acceleration to correct with (the reference's own use of the
full acceleration left it none: from the initial set's corners it fell behind for good)."""
