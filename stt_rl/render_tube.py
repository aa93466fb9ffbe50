"""Frames of rollouts moving through the tube, drawn with matplotlib (Agg, blitted).

Two views. "plane": the tube variables' plane (a 2-D tube, e.g. the turtlebot's x-y), with the
spec's regions, the tube's centre path and its cross-section at the current time. "time": one
panel x_i(t) per tube variable, with the tube's band [lower_i(t), upper_i(t)] (a ball tube's is
c_i(t) -+ r(t)). Each rollout is drawn up to the current time, with a marker there, green if the
STL monitor finds the spec satisfied on it (SAT), red if not (VIOLATED).
"""
from __future__ import annotations

from typing import Iterable, Iterator, Mapping, Sequence

import matplotlib
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Rectangle
from PIL import Image, ImageDraw

VIEWS = ("auto", "plane", "time")
SAT_COLOR, VIOLATED_COLOR = "#1e9641", "#c82828"
TUBE_COLOR, REGION_COLOR = "#4a7bd0", "#7f7f7f"


def choose_view(view: str, variables: Sequence[str], tube_shape: str | None) -> str:
    """"plane" for a 2-D ball tube (a place in the plane), "time" otherwise; or the one asked."""
    if view not in VIEWS:
        raise ValueError(f"view {view!r}: choose one of {', '.join(VIEWS)}")
    if view == "auto":
        return "plane" if len(variables) == 2 and tube_shape == "ball" else "time"
    if view == "plane" and len(variables) != 2:
        raise ValueError(f"view 'plane' needs 2 tube variables, the tube has {len(variables)}: {tuple(variables)}")
    return view


def tube_bounds(tube, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
    """(lower [T, d], upper [T, d], centre [T, d], radius [T] or None) of `tube` at `times`."""
    a, b = (np.asarray(v, np.float64) for v in tube.at(np.asarray(times, np.float32)))
    if tube.shape == "ball":
        return a - b[:, None], a + b[:, None], a, b
    return a, b, 0.5 * (a + b), None


def _region_patch(region, xv: str, yv: str, lims):
    """A patch of `region` in the (xv, yv) plane (bounds on other variables are not drawn), or None."""
    if hasattr(region, "radius"):
        c = dict(region.center)
        if xv in c and yv in c:
            return Circle((c[xv], c[yv]), region.radius)
        return None
    b = {v: (lo, hi) for v, lo, hi in region.bounds}
    if xv not in b and yv not in b:
        return None
    (x0, x1), (y0, y1) = b.get(xv, lims[0]), b.get(yv, lims[1])
    return Rectangle((x0, y0), x1 - x0, y1 - y0)


def _limits(values: Iterable[np.ndarray], pad: float = 0.05):
    lo = min(float(np.nanmin(v)) for v in values)
    hi = max(float(np.nanmax(v)) for v in values)
    span = hi - lo or 1.0
    return lo - pad * span, hi + pad * span


def _finite(x: np.ndarray, cap: float = 1e6) -> np.ndarray:
    return np.clip(np.where(np.isfinite(x), x, np.nan), -cap, cap)


def tube_frames(states: np.ndarray, times: np.ndarray, indices: Iterable[int], *,
                state_names: Sequence[str], satisfied: Sequence[bool], tube=None,
                regions: Mapping[str, object] | None = None, variables: Sequence[str] | None = None,
                view: str = "auto", width: int = 640, height: int = 480, title: str = "",
                ) -> Iterator[np.ndarray]:
    """RGB frames [height, width, 3] of the rollouts `states` [N, T+1, n] (state order
    `state_names`, sample k at `times[k]`) at the sample `indices`.

    tube: the run's tube (its variables are drawn; without one, `variables`, default the whole
    state). regions: the spec's regions, drawn in the plane view. satisfied: [N] the monitor's
    verdict per rollout. view: "auto", "plane" or "time".
    """
    states = _finite(np.asarray(states, np.float64))
    times = np.asarray(times, np.float64)
    names = list(state_names)
    variables = list(tube.variables if tube is not None else (variables or names))
    missing = [v for v in variables if v not in names]
    if missing:
        raise ValueError(f"variables {missing} are not in the state {tuple(names)}")
    idx = [names.index(v) for v in variables]
    x = states[..., idx]  # [N, T+1, d]
    view = choose_view(view, variables, getattr(tube, "shape", None))
    band = tube_bounds(tube, times) if tube is not None else None
    colors = [SAT_COLOR if s else VIOLATED_COLOR for s in satisfied]
    n_sat = int(np.sum(np.asarray(satisfied, bool)))

    with matplotlib.rc_context({"font.size": 9}):
        fig = Figure(figsize=(width / 100, height / 100), dpi=100)
        canvas = FigureCanvasAgg(fig)
        dynamic = []
        if view == "plane":
            ax = fig.add_subplot(1, 1, 1)
            extent = [x[..., 0], x[..., 1]]
            if band is not None:
                extent += [band[0][:, 0], band[1][:, 0], band[0][:, 1], band[1][:, 1]]
            xl, yl = _limits(extent[0::2]), _limits(extent[1::2])
            for name, region in (regions or {}).items():
                patch = _region_patch(region, variables[0], variables[1], (xl, yl))
                if patch is None:
                    continue
                patch.set(facecolor=REGION_COLOR, alpha=0.12, edgecolor=REGION_COLOR, lw=1.0)
                ax.add_patch(patch)
                cx, cy = (patch.center if isinstance(patch, Circle) else
                          (patch.get_x() + patch.get_width() / 2, patch.get_y() + patch.get_height() / 2))
                ax.text(cx, cy, name, ha="center", va="center", color="#444444", fontsize=8)
            if band is not None:
                c = band[2]
                ax.plot(c[:, 0], c[:, 1], color=TUBE_COLOR, lw=0.8, ls="--", alpha=0.6)
                section = (Circle((c[0, 0], c[0, 1]), band[3][0]) if band[3] is not None else
                           Rectangle(tuple(band[0][0]), *(band[1][0] - band[0][0])))
                section.set(facecolor=TUBE_COLOR, alpha=0.25, edgecolor=TUBE_COLOR, animated=True)
                ax.add_patch(section)
                dynamic.append(section)
            lines = [ax.plot([], [], color=col, lw=1.3, animated=True)[0] for col in colors]
            marks = [ax.plot([], [], "o", color=col, ms=5, animated=True)[0] for col in colors]
            ax.set(xlim=xl, ylim=yl, xlabel=variables[0], ylabel=variables[1], aspect="equal")
        else:
            axes = list(np.atleast_1d(fig.subplots(len(variables), 1, sharex=True, squeeze=False)[:, 0]))
            lines, marks, clocks = [], [], []
            for i, ax in enumerate(axes):
                ext = [x[..., i]]
                if band is not None:
                    ax.fill_between(times, band[0][:, i], band[1][:, i], color=TUBE_COLOR, alpha=0.2, lw=0)
                    ext += [band[0][:, i], band[1][:, i]]
                lines += [ax.plot([], [], color=col, lw=1.2, animated=True)[0] for col in colors]
                marks += [ax.plot([], [], "o", color=col, ms=4, animated=True)[0] for col in colors]
                clocks.append(ax.axvline(times[0], color="#555555", lw=0.8, animated=True))
                ax.set(ylim=_limits(ext), xlim=(times[0], times[-1]), ylabel=variables[i])
            axes[-1].set_xlabel("t [s]")
            dynamic += clocks
        handles = [Line2D([], [], color=SAT_COLOR, label=f"SAT ({n_sat})"),
                   Line2D([], [], color=VIOLATED_COLOR, label=f"VIOLATED ({len(colors) - n_sat})")]
        if band is not None:
            handles.append(Line2D([], [], color=TUBE_COLOR, lw=6, alpha=0.3, label="tube"))
        fig.legend(handles=handles, loc="upper right", ncol=len(handles), frameon=False)
        fig.tight_layout(rect=(0, 0, 1, 0.94))
        canvas.draw()
        # Three layers: the static figure, the trails (drawn once, segment by segment, into a saved
        # buffer: redrawing every whole trajectory each frame cost most of the time), and what
        # moves (markers, the tube's section, the clock), drawn over the trails for each frame.
        trail = canvas.copy_from_bbox(fig.bbox)
        n_ep, d = x.shape[0], len(variables)
        last = 0
        for k in indices:
            canvas.restore_region(trail)
            if k > last:
                seg = slice(last, k + 1)
                for e in range(n_ep):
                    if view == "plane":
                        lines[e].set_data(x[e, seg, 0], x[e, seg, 1])
                        fig.draw_artist(lines[e])
                    else:
                        for i in range(d):
                            lines[i * n_ep + e].set_data(times[seg], x[e, seg, i])
                            fig.draw_artist(lines[i * n_ep + e])
                trail = canvas.copy_from_bbox(fig.bbox)
                last = k
            if view == "plane":
                for e in range(n_ep):
                    marks[e].set_data(x[e, k:k + 1, 0], x[e, k:k + 1, 1])
                if band is not None:
                    if band[3] is not None:
                        section.center, section.radius = (band[2][k, 0], band[2][k, 1]), band[3][k]
                    else:
                        section.set_xy(tuple(band[0][k]))
                        section.set_width(band[1][k, 0] - band[0][k, 0])
                        section.set_height(band[1][k, 1] - band[0][k, 1])
            else:
                for i in range(d):
                    for e in range(n_ep):
                        marks[i * n_ep + e].set_data(times[k:k + 1], x[e, k:k + 1, i])
                    clocks[i].set_xdata([times[k], times[k]])
            for artist in dynamic + marks:
                fig.draw_artist(artist)
            frame = Image.fromarray(np.asarray(canvas.buffer_rgba())[..., :3])
            ImageDraw.Draw(frame).text((6, 4), f"{title}  t = {times[k]:.2f} s".strip(), fill=(0, 0, 0))
            yield np.asarray(frame)
