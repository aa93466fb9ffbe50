"""Render rollouts of a run's trained policy: an animated GIF or an MP4.

    python -m stt_rl.render RUN_DIR [--episodes 4] [-o out.gif|out.mp4] [--checkpoint best|last|STEPS]
                            [--fps 15] [--speed X] [--seed S] [--width W] [--height H]
                            [--view auto|plane|time]

The policy of RUN_DIR (a checkpoint) is rolled out from `--episodes` random initial states of the
spec's initial set over the whole horizon, and each rollout is judged by the STL monitor on the spec
(SAT: robustness > 0, else VIOLATED). MJX runs are filmed through `mujoco.Renderer`, headless (EGL
or OSMesa), one tile per rollout; analytic runs are drawn as the state moving through the tube
(`stt_rl.render_tube`). The video plays `--speed` seconds of the rollout per second (default: real
time, or faster for horizons over 20 s, so that a video lasts at most 20 s), then holds the last
frame for a second. A GIF is written with Pillow, an MP4 needs the [render] extra (imageio and
imageio-ffmpeg).

The drawing takes trajectories, not a run: `frames(Rollouts(...), ...)` and `write_video` render
rollouts made any way (e.g. `stt_rl.evaluate`'s npz).
"""
from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time
from typing import Iterable, Iterator, Sequence

import numpy as np

__all__ = ["Rollouts", "RenderError", "playable_fps", "frame_indices", "frames", "write_video", "rollouts", "run_rollouts",
           "render_run", "main", "FORMATS"]

FORMATS = (".gif", ".mp4")
MAX_VIDEO_S = 20.0


class RenderError(RuntimeError):
    """A video that cannot be written: a missing writer, an unknown output format."""


@dataclasses.dataclass(frozen=True)
class Rollouts:
    """Rollouts to draw: states [N, T+1, n] in `state_names` order at `times` [T+1] (seconds),
    the monitor's verdict `satisfied` [N] and `robustness` [N]; for MJX, `qpos` [N, T+1, nq]."""

    states: np.ndarray
    times: np.ndarray
    satisfied: np.ndarray
    robustness: np.ndarray
    state_names: tuple[str, ...]
    qpos: np.ndarray | None = None

    def __post_init__(self):
        n, t1 = np.shape(self.states)[:2]
        if np.shape(self.times) != (t1,) or np.shape(self.satisfied) != (n,):
            raise ValueError(f"Rollouts: states {np.shape(self.states)}, times {np.shape(self.times)} "
                             f"and satisfied {np.shape(self.satisfied)} disagree ([N, T+1, n], [T+1], [N])")


def default_speed(horizon: float) -> float:
    """Real time, or as fast as makes the video last MAX_VIDEO_S seconds for longer horizons."""
    return max(1.0, float(horizon) / MAX_VIDEO_S)


def playable_fps(times: Sequence[float], fps: float, speed: float = 1.0) -> float:
    """`fps`, or fewer where the samples are sparser: a frame per sample at `speed`."""
    dt = float(np.min(np.diff(np.asarray(times, np.float64)))) if len(times) > 1 else 1.0
    return min(float(fps), speed / dt)


def frame_indices(times: Sequence[float], fps: float, speed: float = 1.0) -> list[int]:
    """The sample index each frame shows: `speed` seconds of rollout per second of video at `fps`
    frames per second, the last sample always shown."""
    times = np.asarray(times, np.float64)
    if fps <= 0 or speed <= 0:
        raise ValueError(f"fps and speed must be positive, got fps={fps}, speed={speed}")
    frame_t = np.arange(times[0], times[-1], speed / fps)
    idx = np.searchsorted(times, frame_t - 1e-9 * max(1.0, abs(times[-1])))
    idx = list(dict.fromkeys(int(i) for i in np.clip(idx, 0, len(times) - 1)))
    last = len(times) - 1
    if not idx or idx[-1] != last:
        idx.append(last)
    return idx


def frames(r: Rollouts, indices: Iterable[int], *, tube=None, regions=None, mj_model=None,
           camera=None, view: str = "auto", width: int | None = None, height: int | None = None,
           title: str = "") -> Iterator[np.ndarray]:
    """RGB frames of the rollouts `r` at the sample `indices`: filmed through MuJoCo when `mj_model`
    and `r.qpos` are given (one tile of width x height per rollout, default 320 x 240; `camera`
    see `stt_rl.render_mujoco.camera`), else drawn in the tube (`stt_rl.render_tube.tube_frames`,
    default 640 x 480; `tube`, the spec's `regions`, `view`)."""
    if mj_model is not None and r.qpos is not None:
        from stt_rl.render_mujoco import mujoco_frames  # MuJoCo's GL stack only for MJX runs
        return mujoco_frames(mj_model, r.qpos, indices, satisfied=r.satisfied, robustness=r.robustness,
                             times=r.times, camera_spec=camera, width=width or 320, height=height or 240)
    from stt_rl.render_tube import tube_frames
    return tube_frames(r.states, r.times, indices, state_names=r.state_names, satisfied=r.satisfied,
                       tube=tube, regions=regions, view=view, width=width or 640, height=height or 480,
                       title=title)


def _even(frame: np.ndarray) -> np.ndarray:
    h, w = frame.shape[:2]  # H.264 in yuv420p needs even sides
    return np.pad(frame, ((0, h % 2), (0, w % 2), (0, 0)), mode="edge") if (h % 2 or w % 2) else frame


def _gif(frames: list[np.ndarray], path: str, fps: float, hold: float) -> None:
    from PIL import Image

    # One adaptive palette for the whole video, from a mosaic of frames spread over it (the last
    # holds every trail): no flicker between frames, and 10x faster than quantizing each frame
    # by median cut as Pillow does by default (62 s against 6 s for 371 frames of 640 x 480).
    picks = sorted({0, len(frames) // 3, 2 * len(frames) // 3, len(frames) - 1})
    mosaic = Image.fromarray(np.concatenate([frames[i][::2, ::2] for i in picks], axis=0))
    palette = mosaic.quantize(colors=255, method=Image.Quantize.FASTOCTREE)
    images = [Image.fromarray(f).quantize(palette=palette, dither=Image.Dither.NONE) for f in frames]
    durations = [1000.0 / fps] * len(images)
    durations[-1] += 1000.0 * hold
    images[0].save(path, save_all=True, append_images=images[1:], duration=durations, loop=0)


def write_video(frames: Iterable[np.ndarray], path: str, fps: float, hold: float = 1.0) -> int:
    """Write RGB `frames` to `path` at `fps`, the last frame held `hold` seconds more; returns
    the number of frames. .gif: looping, one adaptive palette, through Pillow (matplotlib's image
    library); .mp4: H.264 through imageio and imageio-ffmpeg (the [render] extra)."""
    ext = os.path.splitext(path)[1].lower()
    if ext not in FORMATS:
        raise RenderError(f"output {path!r}: the format comes from the extension, one of {', '.join(FORMATS)}")
    if ext == ".gif":
        frames = [np.ascontiguousarray(f) for f in frames]
        if not frames:
            raise RenderError(f"output {path!r}: no frames to write")
        _gif(frames, path, fps, hold)
        return len(frames)
    try:
        import imageio.v2 as iio2
        import imageio_ffmpeg  # noqa: F401
    except ImportError:
        raise RenderError("writing MP4 needs imageio and imageio-ffmpeg: pip install 'stt-rl[render]'") from None
    writer = iio2.get_writer(path, format="FFMPEG", mode="I", fps=fps, codec="libx264",
                             pixelformat="yuv420p", macro_block_size=1)
    count = 0
    try:
        f = None
        for f in frames:
            writer.append_data(_even(np.ascontiguousarray(f)))
            count += 1
        for _ in range(int(round(hold * fps)) if f is not None else 0):
            writer.append_data(_even(np.ascontiguousarray(f)))
    finally:
        writer.close()
    return count


# --------------------------------------------------------------------------- rollouts of a policy


def rollouts(env, policy, params, spec, key, episodes: int, *, until: str = "paper",
             action_repeat: int = 1) -> Rollouts:
    """`episodes` deterministic closed-loop rollouts of `policy(params, obs)` on `env` over its
    horizon from initial states drawn with `key`, judged by the STL monitor on `spec` (as
    `stt_rl.evaluator` judges them), with MuJoCo's qpos recorded for an MJX env."""
    import jax
    import jax.numpy as jnp

    from envs.base import state_indices
    from stt_rl import stl

    names = tuple(env.state_names)
    n, steps, dt, k = len(names), int(round(env.horizon / env.dt)), float(env.dt), int(action_repeat)
    s0 = jax.vmap(env.reset)(jax.random.split(key, episodes))
    mjx = hasattr(s0.pipeline_state, "qpos")

    def record(s):
        return (s.obs[..., :n], s.pipeline_state.qpos if mjx else None)

    def body(carry, i):
        s, held = carry
        a = jax.lax.cond(i % k == 0, lambda o: policy(params, o).astype(held.dtype), lambda o: held, s.obs)
        s = jax.vmap(env.step)(s, a)
        return (s, a), record(s)

    @jax.jit
    def run(s0):
        held = jnp.zeros((episodes, int(env.action_size)), jnp.float32)
        _, rec = jax.lax.scan(body, (s0, held), jnp.arange(steps))
        rec = jax.tree.map(lambda first, rest: jnp.swapaxes(jnp.concatenate([first[None], rest]), 0, 1),
                           record(s0), rec)
        signal = rec[0][..., state_indices(spec.variables, names)]
        rob = stl.robustness(spec.formula, signal, dt, variables=tuple(spec.variables), until=until, jit=False)
        return rec, rob

    (x, qpos), rob = jax.device_get(run(s0))
    rob = np.asarray(rob)
    return Rollouts(np.asarray(x), np.arange(steps + 1) * dt, rob > 0, rob, names,
                    None if qpos is None else np.asarray(qpos))


def run_rollouts(run_dir: str, *, episodes: int = 4, checkpoint: str = "best", seed: int | None = None):
    """(Rollouts, task, bare env) of the policy stored in `run_dir` at `checkpoint` ("best",
    "last" or an env-step count), from initial states of rng `seed` (default: run.seed)."""
    import jax

    from stt_rl import checkpoint as ckpt
    from stt_rl import task as task_mod
    from stt_rl.config import ConfigError
    from stt_rl.evaluate import _checkpoint_step

    cfg = task_mod.load_config(os.path.join(run_dir, "config.toml"))
    task = task_mod.build_task(cfg, run_dir=run_dir)
    cfg = task.config  # every default chosen (task.resolve)
    trainer = task_mod.build_trainer(cfg, task.train_env)
    mgr = ckpt.Checkpointer(os.path.join(run_dir, "checkpoints"), cfg.run.keep_checkpoints)
    try:
        if mgr.latest_step() is None:
            raise ConfigError(f"{run_dir}: no checkpoint to render (checkpoints/ is empty)")
        state, _ = mgr.restore(trainer, which=_checkpoint_step(mgr, str(checkpoint)))
    finally:
        mgr.close()
    key = jax.random.fold_in(jax.random.PRNGKey(cfg.run.seed if seed is None else seed), 0x5EED)
    r = rollouts(task.env, trainer.policy, trainer.seed_params(state, 0), task.spec, key, episodes,
                 until=cfg.spec.until, action_repeat=getattr(trainer, "action_repeat", 1))
    return r, task, _bare(task.env)


def _bare(env):
    while hasattr(env, "env"):
        env = env.env
    return env


def render_run(run_dir: str, out: str, *, episodes: int = 4, checkpoint: str = "best",
               seed: int | None = None, fps: float = 15.0, speed: float | None = None,
               width: int | None = None, height: int | None = None, view: str = "auto",
               hold: float = 1.0) -> dict:
    """Render `episodes` rollouts of the policy in `run_dir` into `out` (.gif or .mp4); returns
    what was written (frames, seconds, satisfied count, the mode: "mujoco" or "tube")."""
    if os.path.splitext(out)[1].lower() not in FORMATS:
        raise RenderError(f"-o {out}: the format comes from the extension, one of {', '.join(FORMATS)}")
    t0 = time.time()
    r, task, bare = run_rollouts(run_dir, episodes=episodes, checkpoint=checkpoint, seed=seed)
    t_roll = time.time() - t0
    speed = speed or default_speed(r.times[-1])
    fps = playable_fps(r.times, fps, speed)
    idx = frame_indices(r.times, fps, speed)
    mj_model = getattr(bare, "mj_model", None)
    name = os.path.basename(os.path.abspath(run_dir))
    stream = frames(r, idx, tube=task.tube, regions=getattr(task.spec, "regions", None),
                    mj_model=mj_model, camera=getattr(bare, "camera", None), view=view,
                    width=width, height=height, title=name)
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    count = write_video(stream, out, fps, hold)
    return dict(out=out, frames=count, fps=fps, speed=speed, episodes=episodes,
                satisfied=int(np.sum(r.satisfied)), mode="mujoco" if mj_model is not None else "tube",
                rollout_s=t_roll, total_s=time.time() - t0, bytes=os.path.getsize(out))


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m stt_rl.render", description=__doc__.split("\n\n")[0])
    p.add_argument("run_dir", help="a run directory (python -m stt_rl.train writes one)")
    p.add_argument("-o", "--out", default=None, help="output .gif or .mp4 (default: RUN_DIR/rollouts.gif)")
    p.add_argument("--episodes", type=int, default=4, help="rollouts to show (default 4)")
    p.add_argument("--checkpoint", default="best", help="best, last, or an env-step count")
    p.add_argument("--seed", type=int, default=None, help="rng seed of the initial states (default run.seed)")
    p.add_argument("--fps", type=float, default=15.0, help="frames per second (default 15)")
    p.add_argument("--speed", type=float, default=None,
                   help=f"rollout seconds per video second (default 1, faster past {MAX_VIDEO_S:g} s horizons)")
    p.add_argument("--width", type=int, default=None, help="pixels (tube view 640; MuJoCo, per rollout, 320)")
    p.add_argument("--height", type=int, default=None, help="pixels (tube view 480; MuJoCo, per rollout, 240)")
    p.add_argument("--view", default="auto", choices=("auto", "plane", "time"),
                   help="analytic runs: the tube variables' plane, or x_i(t) panels (auto: plane for 2-D ball tubes)")
    a = p.parse_args(argv)
    out = a.out or os.path.join(a.run_dir, "rollouts.gif")
    problems = [f"--{k} must be positive" for k in ("episodes", "fps", "speed", "width", "height")
                if getattr(a, k) is not None and not getattr(a, k) > 0]
    if not os.path.isfile(os.path.join(a.run_dir, "config.toml")):
        problems.append(f"{a.run_dir}: not a run directory (no config.toml)")
    if os.path.splitext(out)[1].lower() not in FORMATS:
        problems.append(f"-o {out}: the format comes from the extension, one of {', '.join(FORMATS)}")
    if problems:
        print(f"render: {problems[0]}", file=sys.stderr)
        return 2
    from envs import FactoryError
    from stt_rl.config import ConfigError
    from stt_rl.render_mujoco import NoHeadlessGL
    from stt_rl.stl import SpecError
    from stt_rl.tubes import TubeInfeasibleError, TubeTimeoutError

    try:
        info = render_run(a.run_dir, out, episodes=a.episodes, checkpoint=a.checkpoint, seed=a.seed,
                          fps=a.fps, speed=a.speed, width=a.width, height=a.height, view=a.view)
    except (ConfigError, SpecError, FactoryError, TubeInfeasibleError, TubeTimeoutError, NoHeadlessGL,
            RenderError) as e:
        print(f"render: {e}", file=sys.stderr)
        return 2
    print(f"wrote {info['out']}: {info['frames']} frames at {info['fps']:g} fps ({info['speed']:g}x), "
          f"{info['satisfied']} of {info['episodes']} rollouts SAT, {info['bytes'] / 1e6:.2f} MB, "
          f"{info['total_s']:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
