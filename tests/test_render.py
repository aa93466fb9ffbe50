"""Rendering: frames of rollouts in the tube (matplotlib) and through MuJoCo (headless), the GIF
and MP4 writers, and `python -m stt_rl.render` on a tiny run."""
from __future__ import annotations

import os

import numpy as np
import pytest
from PIL import Image

from stt_rl import stl, tubes
from stt_rl.render import Rollouts, frame_indices, frames, main, playable_fps, write_video
from stt_rl.render_tube import SAT_COLOR, VIOLATED_COLOR, choose_view, tube_bounds

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EXP = os.path.join(ROOT, "experiments")


def _rgb(hex_color):
    return tuple(int(hex_color[i:i + 2], 16) for i in (1, 3, 5))


def _has_color(img: np.ndarray, rgb, tol=12) -> bool:
    return bool(np.any(np.all(np.abs(img.astype(int) - np.asarray(rgb)) <= tol, axis=-1)))


def _rollouts(tube, names, dt, horizon, n=3):
    """Rollouts along the tube's centre, the last one pushed out of it."""
    times = np.arange(int(round(horizon / dt)) + 1) * dt
    _, _, centre, _ = tube_bounds(tube, times)
    states = np.zeros((n, len(times), len(names)), np.float32)
    for i, v in enumerate(tube.variables):
        states[..., names.index(v)] = centre[None, :, i]
    states[-1, :, names.index(tube.variables[0])] += 50.0
    sat = np.array([True] * (n - 1) + [False])
    return Rollouts(states, times, sat, np.where(sat, 0.1, -1.0), tuple(names))


def test_frame_indices():
    t = np.arange(101) * 0.1  # 10 s
    idx = frame_indices(t, fps=10, speed=1.0)
    assert idx[:3] == [0, 1, 2] and idx[-1] == 100 and len(idx) == 101
    idx = frame_indices(t, fps=5, speed=2.0)  # 0.4 s of rollout a frame
    assert idx[:3] == [0, 4, 8] and idx[-1] == 100
    assert frame_indices(t, fps=1, speed=100.0) == [0, 100]
    with pytest.raises(ValueError, match="positive"):
        frame_indices(t, fps=0)
    # samples 0.1 s apart can't fill 15 frames a second of real time: 10 fps plays it at 1x
    assert playable_fps(t, 15, 1.0) == pytest.approx(10.0) and playable_fps(t, 15, 2.0) == 15


def test_choose_view():
    assert choose_view("auto", ("x", "y"), "ball") == "plane"
    assert choose_view("auto", ("x", "theta"), "rect") == "time"
    assert choose_view("auto", ("w1", "w2", "w3"), "rect") == "time"
    with pytest.raises(ValueError, match="needs 2 tube variables"):
        choose_view("plane", ("w1", "w2", "w3"), "rect")


def test_tube_view_writes_a_10_frame_gif(tmp_path):
    spec = stl.load_spec(os.path.join(EXP, "specs", "phi1.toml"))
    tube = tubes.load(os.path.join(EXP, "tubes", "phi1.json"))  # the turtlebot's x-y ball tube
    r = _rollouts(tube, ["x", "y", "theta"], 0.1, spec.horizon)
    idx = frame_indices(r.times, fps=10, speed=r.times[-1] / 0.9)  # 10 frames
    assert len(idx) == 10
    out = tmp_path / "plane.gif"
    n = write_video(frames(r, idx, tube=tube, regions=spec.regions, width=320, height=240), str(out), fps=10,
                    hold=0.5)
    assert n == 10
    with Image.open(out) as im:
        assert im.n_frames == 10 and im.size == (320, 240)
        im.seek(9)
        last = np.asarray(im.convert("RGB"))
        assert im.info.get("duration") == pytest.approx(600, abs=10)  # 100 ms + the 0.5 s hold
    assert _has_color(last, _rgb(SAT_COLOR)) and _has_color(last, _rgb(VIOLATED_COLOR))


def test_time_view_panels_and_mp4(tmp_path):
    pytest.importorskip("imageio_ffmpeg")
    import imageio.v2 as iio

    tube = tubes.load(os.path.join(EXP, "tubes", "phi3_reference.json"))  # spacecraft: 3-D box tube
    r = _rollouts(tube, ["w1", "w2", "w3"], 0.1, 15.0, n=2)
    idx = frame_indices(r.times, fps=10, speed=15.0)[:10]
    fr = list(frames(r, idx, tube=tube, width=301, height=201))  # odd sides: padded for H.264
    assert len(fr) == 10 and fr[0].shape == (201, 301, 3)
    assert not np.array_equal(fr[1], fr[-1])  # the rollouts move
    out = tmp_path / "time.mp4"
    assert write_video(fr, str(out), fps=10, hold=0.0) == 10
    video = iio.mimread(str(out), format="FFMPEG")
    assert len(video) == 10 and video[0].shape == (202, 302, 3)


def test_writer_rejects_unknown_formats(tmp_path):
    from stt_rl.render import RenderError

    with pytest.raises(RenderError, match="one of .gif, .mp4"):
        write_video([np.zeros((4, 4, 3), np.uint8)], str(tmp_path / "x.avi"), fps=5)


def test_mujoco_tiles_headless():
    import envs
    from stt_rl.render_mujoco import NoHeadlessGL, gl_backend, mujoco_frames

    try:
        gl_backend()
    except NoHeadlessGL as e:
        pytest.skip(str(e))
    env = envs.dynamics("cartpole", "mjx")
    nq = env.mj_model.nq
    qpos = np.zeros((2, 4, nq))
    qpos[:, :, 1] = np.linspace(np.pi, 0, 4)  # the pole swings up
    qpos[1, :, 0] = 1.0
    out = list(mujoco_frames(env.mj_model, qpos, [0, 3], satisfied=[True, False], robustness=[0.2, -0.5],
                             times=np.arange(4) * 0.02, camera_spec=env.camera, width=160, height=120))
    assert len(out) == 2 and out[0].shape == (126, 2 * 166, 3)
    assert tuple(out[0][60, 1]) == (30, 150, 60) and tuple(out[0][60, 166 + 1]) == (200, 40, 40)  # borders
    assert not np.array_equal(out[0], out[1])


# ------------------------------------------------------------------ the CLI on a tiny run

TINY = ["sac.num_envs=16", "sac.batch_size=32", "sac.updates_per_step=1", "sac.hidden_sizes=[16,16]",
        "sac.learning_starts=160", "run.total_steps=320", "run.eval_every=320", "run.eval_episodes=8",
        "run.final_eval_episodes=8", "run.tensorboard=false", "run.figures=false"]


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    from stt_rl import train

    out = tmp_path_factory.mktemp("render") / "run"
    assert train.main([os.path.join(EXP, "..", "tests", "data", "quickstart_fixed.toml"), *TINY, f"run.out_dir={out}", "--no-eval"]) == 0
    return out


def test_render_cli_on_a_run(tiny_run, tmp_path, capsys):
    out = tmp_path / "q.gif"
    assert main([str(tiny_run), "--episodes", "3", "-o", str(out), "--fps", "4", "--width", "200",
                 "--height", "160", "--checkpoint", "last"]) == 0
    assert "of 3 rollouts SAT" in capsys.readouterr().out
    with Image.open(out) as im:
        assert im.size == (200, 160) and im.n_frames == 21  # 5 s at 4 fps, and the last sample


def test_render_cli_errors(tiny_run, tmp_path, capsys):
    assert main([str(tmp_path), "-o", str(tmp_path / "x.gif")]) == 2
    assert "not a run directory" in capsys.readouterr().err
    assert main([str(tiny_run), "-o", str(tmp_path / "x.webm")]) == 2
    assert "one of .gif, .mp4" in capsys.readouterr().err
    assert main([str(tiny_run), "--fps", "0"]) == 2
    assert "--fps must be positive" in capsys.readouterr().err
    assert main([str(tiny_run), "--checkpoint", "12345", "-o", str(tmp_path / "x.gif")]) == 2
    assert "no checkpoint at 12345 env steps" in capsys.readouterr().err


def test_no_headless_gl_is_one_clear_error(monkeypatch):
    from stt_rl import render_mujoco

    monkeypatch.setattr(render_mujoco, "_probe", lambda backend: f"no {backend} here")
    monkeypatch.delenv("MUJOCO_GL", raising=False)
    render_mujoco.gl_backend.cache_clear()
    try:
        with pytest.raises(render_mujoco.NoHeadlessGL, match="egl: no egl here; osmesa: no osmesa here.*libosmesa6"):
            render_mujoco.gl_backend()
        monkeypatch.setenv("MUJOCO_GL", "glx")
        render_mujoco.gl_backend.cache_clear()
        with pytest.raises(render_mujoco.NoHeadlessGL, match="glx: no glx here.*unset MUJOCO_GL"):
            render_mujoco.gl_backend()
    finally:
        render_mujoco.gl_backend.cache_clear()
