"""Frames of MJX rollouts through `mujoco.Renderer`, headless (EGL or OSMesa), one tile per rollout.

The GL backend: $MUJOCO_GL if set, else the first of EGL and OSMesa that can render here. Each is
probed in a child process, because a failed attempt leaves PyOpenGL bound to that platform. MuJoCo
fixes its GL backend when `mujoco` is first imported (brax imports it early, before a render is
asked for), so the renderer is built with the chosen backend's context class directly.
"""
from __future__ import annotations

import functools
import importlib
import math
import os
import subprocess
import sys
from typing import Iterable, Iterator, Sequence
from unittest import mock

import mujoco
import numpy as np
from mujoco.rendering.classic import gl_context
from PIL import Image, ImageDraw

HEADLESS = ("egl", "osmesa")
SAT_RGB, VIOLATED_RGB = (30, 150, 60), (200, 40, 40)
_PROBE = ("import os, sys; os.environ['MUJOCO_GL'] = sys.argv[1]; import mujoco; "
          "r = mujoco.Renderer(mujoco.MjModel.from_xml_string('<mujoco/>'), 8, 8); r.render(); r.close()")


class NoHeadlessGL(RuntimeError):
    """Neither EGL nor OSMesa can render on this machine (and MUJOCO_GL names no working backend)."""


def _probe(backend: str) -> str | None:
    """None if `backend` renders in a fresh process, else the last line of its error."""
    try:
        p = subprocess.run([sys.executable, "-c", _PROBE, backend], capture_output=True, text=True,
                           timeout=120, env={**os.environ, "PYOPENGL_PLATFORM": backend})
    except (OSError, subprocess.TimeoutExpired) as e:
        return f"{type(e).__name__}: {e}"
    if p.returncode == 0:
        return None
    lines = [line for line in p.stderr.strip().splitlines() if line.strip()]
    return lines[-1] if lines else f"exit code {p.returncode}"


@functools.lru_cache(maxsize=None)
def gl_backend() -> str:
    """The headless OpenGL backend MuJoCo renders with here: "egl" or "osmesa" (or $MUJOCO_GL)."""
    chosen = os.environ.get("MUJOCO_GL", "").strip().lower()
    candidates = (chosen,) if chosen else HEADLESS
    errors = []
    for backend in candidates:
        err = _probe(backend)
        if err is None:
            return backend
        errors.append(f"{backend}: {err}")
    hint = ("unset MUJOCO_GL or set it to egl or osmesa" if chosen else
            "install EGL (Debian: libegl1 and libegl-mesa0, or NVIDIA's driver) or OSMesa (libosmesa6)")
    raise NoHeadlessGL(f"no headless OpenGL for MuJoCo ({'; '.join(errors)}): {hint}")


def make_renderer(model: mujoco.MjModel, height: int, width: int) -> mujoco.Renderer:
    """A `mujoco.Renderer` of `model` at height x width on the headless backend `gl_backend()`."""
    backend = gl_backend()
    os.environ.setdefault("PYOPENGL_PLATFORM", backend)
    ctx = importlib.import_module(f"mujoco.{backend}").GLContext
    model.vis.global_.offwidth = max(int(model.vis.global_.offwidth), width)
    model.vis.global_.offheight = max(int(model.vis.global_.offheight), height)
    # Without shadows and reflections a scene lit by one light reads dark: lift the headlight.
    model.vis.headlight.ambient[:] = np.maximum(model.vis.headlight.ambient, 0.35)
    model.vis.headlight.diffuse[:] = np.maximum(model.vis.headlight.diffuse, 0.6)
    with mock.patch.object(gl_context, "GLContext", ctx):
        return mujoco.Renderer(model, height, width)


def camera(model: mujoco.MjModel, spec=None) -> mujoco.MjvCamera | str:
    """The camera of `spec`: a camera name of the model (returned as is), free-camera settings
    {"lookat", "distance", "azimuth", "elevation"}, or None for a free camera over the whole model."""
    if isinstance(spec, str):
        return spec
    cam = mujoco.MjvCamera()
    mujoco.mjv_defaultFreeCamera(model, cam)
    for key, value in (spec or {}).items():
        if key == "lookat":
            cam.lookat[:] = value
        elif key in ("distance", "azimuth", "elevation"):
            setattr(cam, key, float(value))
        else:
            raise ValueError(f"camera: unknown key {key!r}; valid: lookat, distance, azimuth, elevation")
    return cam


def _label(tile: np.ndarray, text: str, rgb: tuple[int, int, int], border: int) -> np.ndarray:
    h, w = tile.shape[:2]
    out = np.empty((h + 2 * border, w + 2 * border, 3), np.uint8)
    out[...] = rgb
    out[border:border + h, border:border + w] = tile
    img = Image.fromarray(out)
    draw = ImageDraw.Draw(img)
    x0, y0, x1, y1 = draw.textbbox((0, 0), text)
    draw.rectangle((border, border, border + x1 - x0 + 8, border + y1 - y0 + 6), fill=rgb)
    draw.text((border + 4 - x0, border + 3 - y0), text, fill=(255, 255, 255))
    return np.asarray(img)


def mujoco_frames(model: mujoco.MjModel, qpos: np.ndarray, indices: Iterable[int], *,
                  satisfied: Sequence[bool], robustness: Sequence[float], times: np.ndarray,
                  camera_spec=None, width: int = 320, height: int = 240, shadows: bool = False,
                  ) -> Iterator[np.ndarray]:
    """RGB frames [H, W, 3] of the rollouts `qpos` [N, T+1, nq] of `model` at the sample `indices`:
    the N rollouts side by side, each framed and labelled SAT (green) or VIOLATED (red) with its
    robustness, the time on top. Shadows, reflections and the skybox are off unless `shadows`
    (software GL draws 10-20x faster without them)."""
    qpos = np.asarray(qpos)
    n = qpos.shape[0]
    cols = math.ceil(math.sqrt(n))
    rows = math.ceil(n / cols)
    border = 3
    renderer = make_renderer(model, height, width)
    cam = camera(model, camera_spec)
    data = mujoco.MjData(model)
    off = [mujoco.mjtRndFlag.mjRND_SHADOW, mujoco.mjtRndFlag.mjRND_REFLECTION, mujoco.mjtRndFlag.mjRND_SKYBOX]
    blank = np.full((height + 2 * border, width + 2 * border, 3), 255, np.uint8)
    try:
        for k in indices:
            tiles = []
            for e in range(n):
                data.qpos[:] = qpos[e, k]
                mujoco.mj_kinematics(model, data)
                renderer.update_scene(data, camera=cam)
                if not shadows:
                    for flag in off:
                        renderer.scene.flags[flag] = 0
                ok = bool(satisfied[e])
                text = f"{'SAT' if ok else 'VIOLATED'}  rho {float(robustness[e]):+.3g}   t = {times[k]:.2f} s"
                tiles.append(_label(renderer.render(), text, SAT_RGB if ok else VIOLATED_RGB, border))
            tiles += [blank] * (rows * cols - n)
            yield np.concatenate([np.concatenate(tiles[r * cols:(r + 1) * cols], axis=1)
                                  for r in range(rows)], axis=0)
    finally:
        renderer.close()
