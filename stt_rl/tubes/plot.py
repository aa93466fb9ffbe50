"""Figures of a tube: each dimension against time (the regions the formula names as bands), a 2-D
view with the regions drawn and the tube swept over many times, and a 3-D view (x-y-t for a 2-D
tube, the three state dimensions for a 3-D one).

When the tube carries a planned reference (``tube.meta["reference"]``: times, states, inputs and
the input set), its tube variables are drawn as a line inside each tube panel and in the 2-D
view, and a last panel shows the input over its limit against time, with the peak marked:
per input |u_i - mid_i| / half_i for a box, ||u|| / r for a ball (1 is the limit)."""
from __future__ import annotations

import itertools

import numpy as np

from stt_rl.stl import formula as fm
from stt_rl.stl.spec import as_spec

from .tube import Tube
from .tubefile import is_plan_reference

__all__ = ["plot_tube", "input_ratio"]

_COLORS = ["tab:green", "tab:blue", "tab:purple", "tab:olive", "tab:cyan", "tab:brown"]


def _regions(spec):
    # the formula's regions only: a region the file defines but the formula never names would
    # stretch the axes and says nothing about the tube
    return {} if spec is None else dict(spec.formula.regions)


def input_ratio(ref: dict) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """The reference's input over its limit: (step times [N], ratios [N, k], labels). A box gives
    one column per input, |u_i - mid_i| / half_i; a ball one column, ||u|| / r."""
    t = np.asarray(ref["t"], dtype=np.float64)[:-1]
    u = np.asarray(ref["inputs"], dtype=np.float64)
    s = ref["input_set"]
    if s["kind"] == "box":
        lo, hi = np.asarray(s["low"], dtype=np.float64), np.asarray(s["high"], dtype=np.float64)
        names = ref.get("input_names") or [f"u{i}" for i in range(u.shape[1])]
        return t, np.abs(u - 0.5 * (lo + hi)) / (0.5 * (hi - lo)), [f"|{n} - mid| / half" for n in names]
    return t, (np.linalg.norm(u, axis=1) / float(s["radius"]))[:, None], ["||u|| / r"]


def _plot_inputs(ax, ref, T):
    t, ratio, labels = input_ratio(ref)
    for j in range(ratio.shape[1]):
        ax.step(t, ratio[:, j], where="post", lw=0.9, label=labels[j])
    k, j = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
    peak = float(ratio[k, j])
    ax.axhline(1.0, color="tab:red", lw=0.8, ls="--", label="limit")
    ax.plot([t[k]], [peak], "v", color="k", ms=6)
    ax.annotate(f"peak {peak:.3g} at t = {t[k]:.3g} s", (t[k], peak), textcoords="offset points",
                xytext=(6, 6), fontsize=8)
    ax.set_ylim(0, max(1.1, 1.15 * peak))
    ax.set_xlim(0, T)
    ax.set_ylabel("input / limit")
    ax.set_xlabel("t (s)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper right")


def _negated_regions(spec):
    if spec is None:
        return set()
    out = set()
    for node in fm.subformulas(fm.nnf(spec.formula)):
        if isinstance(node, fm.Not) and isinstance(node.arg, fm.InRegion):
            out.add(node.arg.name)
    return out


def _bounds(tube: Tube, t):
    vals = tube.at_np(t)
    if tube.shape == "rect":
        return vals[0], vals[1]
    C, R = vals
    return C - R[:, None], C + R[:, None]


def _region_interval(reg, v):
    if isinstance(reg, fm.Box):
        for n, lo, hi in reg.bounds:
            if n == v:
                return lo, hi
        return None
    for n, c in reg.center:
        if n == v:
            return c - reg.radius, c + reg.radius
    return None


def _box_edges(lo, hi):
    corners = np.array(list(itertools.product(*zip(lo, hi))))
    for i, j in itertools.combinations(range(len(corners)), 2):
        if np.sum(corners[i] != corners[j]) == 1:
            yield corners[[i, j]]


def plot_tube(tube: Tube, spec=None, path=None, *, n: int = 400, title: str | None = None):
    """Draw ``tube`` (with the regions of ``spec``, a Spec or spec file, when given) on ``n``
    times, and its planned reference when its meta has one; save to ``path`` if given, under
    ``title`` (default: the tube's form and margin). Returns the matplotlib Figure."""
    import matplotlib

    if path is not None:
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle, Rectangle

    if spec is not None:
        spec = as_spec(spec)
    T = tube.horizon
    t = np.linspace(0.0, T, n)
    lo, hi = _bounds(tube, t)
    d = tube.dim
    regs = _regions(spec)
    neg = _negated_regions(spec)
    color = {name: ("tab:red" if name in neg else _COLORS[i % len(_COLORS)])
             for i, name in enumerate(sorted(regs))}
    ref = tube.meta.get("reference")
    ref = ref if is_plan_reference(ref) else None
    ref_t = None if ref is None else np.asarray(ref["t"], dtype=np.float64)
    ref_x = None if ref is None else np.asarray(ref["states"], dtype=np.float64)
    ref_col = {} if ref is None else {v: ref["state_names"].index(v) for v in tube.variables
                                      if v in ref["state_names"]}
    rows = d + (ref is not None)
    fig = plt.figure(figsize=(13, max(3.2 * rows, 6.5)))
    gs = fig.add_gridspec(rows, 2, width_ratios=[1.25, 1]) if d >= 2 else fig.add_gridspec(rows, 1)
    for i, v in enumerate(tube.variables):
        ax = fig.add_subplot(gs[i, 0])
        for name, reg in regs.items():
            iv = _region_interval(reg, v)
            if iv is not None and np.isfinite(iv).all():
                ax.axhspan(iv[0], iv[1], color=color[name], alpha=0.12, lw=0)
                ax.text(T * 1.005, 0.5 * (iv[0] + iv[1]), name, fontsize=7, va="center", color=color[name])
        ax.fill_between(t, lo[:, i], hi[:, i], color="tab:orange", alpha=0.45, lw=0, label="tube")
        ax.plot(t, 0.5 * (lo[:, i] + hi[:, i]), color="tab:orange", lw=0.8)
        if v in ref_col:
            ax.plot(ref_t, ref_x[:, ref_col[v]], color="k", lw=1.0, label="reference")
            ax.legend(fontsize=7, loc="upper right")
        ax.set_ylabel(v)
        ax.set_xlim(0, T)
        ax.grid(alpha=0.3)
        if i == d - 1:
            ax.set_xlabel("t (s)")
    if ref is not None:
        _plot_inputs(fig.add_subplot(gs[d, 0]), ref, T)
    # 2-D view of the first two variables
    if d >= 2:
        ax = fig.add_subplot(gs[: max(1, rows // 2), 1])
        v0, v1 = tube.variables[:2]
        for name, reg in regs.items():
            a, b = _region_interval(reg, v0), _region_interval(reg, v1)
            if a is None or b is None:
                continue
            if isinstance(reg, fm.Box):
                ax.add_patch(Rectangle((a[0], b[0]), a[1] - a[0], b[1] - b[0], color=color[name],
                                       alpha=0.25 if name not in neg else 0.45, lw=0))
            else:
                c = dict(reg.center)
                ax.add_patch(Circle((c[v0], c[v1]), reg.radius, color=color[name], alpha=0.3, lw=0))
            ax.text(0.5 * (a[0] + a[1]), 0.5 * (b[0] + b[1]), name, ha="center", va="center", fontsize=8)
        ts = np.linspace(0, T, 120)
        vals = tube.at_np(ts)
        cmap = plt.get_cmap("viridis")
        for k, tk in enumerate(ts):
            col = cmap(tk / T)
            if tube.shape == "rect":
                L, U = vals[0][k], vals[1][k]
                ax.add_patch(Rectangle((L[0], L[1]), U[0] - L[0], U[1] - L[1], fill=False, ec=col, lw=0.5, alpha=0.7))
            else:
                ax.add_patch(Circle((vals[0][k][0], vals[0][k][1]), vals[1][k], fill=False, ec=col, lw=0.5, alpha=0.7))
        mid = 0.5 * (lo + hi)
        ax.plot(mid[:, 0], mid[:, 1], "k-", lw=0.8)
        if v0 in ref_col and v1 in ref_col:
            ax.plot(ref_x[:, ref_col[v0]], ref_x[:, ref_col[v1]], color="tab:red", lw=1.0, label="reference")
            ax.legend(fontsize=7)
        ax.set_xlabel(v0)
        ax.set_ylabel(v1)
        ax.autoscale_view()
        allx = np.concatenate([lo[:, 0], hi[:, 0]] + [np.array(_region_interval(r, v0)) for r in regs.values()
                                                      if _region_interval(r, v0) is not None])
        ally = np.concatenate([lo[:, 1], hi[:, 1]] + [np.array(_region_interval(r, v1)) for r in regs.values()
                                                      if _region_interval(r, v1) is not None])
        ax.set_xlim(allx.min(), allx.max())
        ax.set_ylim(ally.min(), ally.max())
        ax.set_aspect("equal" if tube.shape == "ball" else "auto")
        ax.set_title("tube swept over time (colour = t)", fontsize=9)
        ax.grid(alpha=0.3)
        # 3-D view
        ax3 = fig.add_subplot(gs[max(1, rows // 2):, 1], projection="3d")
        ts = np.linspace(0, T, 60)
        vals = tube.at_np(ts)
        if d == 2:
            for k, tk in enumerate(ts):
                col = cmap(tk / T)
                if tube.shape == "ball":
                    th = np.linspace(0, 2 * np.pi, 40)
                    ax3.plot(vals[0][k][0] + vals[1][k] * np.cos(th), vals[0][k][1] + vals[1][k] * np.sin(th),
                             tk, color=col, lw=0.6)
                else:
                    L, U = vals[0][k], vals[1][k]
                    xs = [L[0], U[0], U[0], L[0], L[0]]
                    ys = [L[1], L[1], U[1], U[1], L[1]]
                    ax3.plot(xs, ys, tk, color=col, lw=0.6)
            for name, reg in regs.items():
                a, b = _region_interval(reg, v0), _region_interval(reg, v1)
                if a is None or b is None or not isinstance(reg, fm.Box):
                    continue
                xs = [a[0], a[1], a[1], a[0], a[0]]
                ys = [b[0], b[0], b[1], b[1], b[0]]
                for tk in (0, T):
                    ax3.plot(xs, ys, tk, color=color[name], lw=1.0)
                for x_, y_ in zip(xs[:4], ys[:4]):
                    ax3.plot([x_, x_], [y_, y_], [0, T], color=color[name], lw=0.5, alpha=0.6)
            ax3.set_xlabel(v0), ax3.set_ylabel(v1), ax3.set_zlabel("t (s)")
        else:
            v2 = tube.variables[2]
            lo3, hi3 = _bounds(tube, ts)
            for k, tk in enumerate(ts[::3]):
                kk = 3 * k
                for e in _box_edges(lo3[kk, :3], hi3[kk, :3]):
                    ax3.plot(e[:, 0], e[:, 1], e[:, 2], color=cmap(tk / T), lw=0.5, alpha=0.8)
            for name, reg in regs.items():
                ivs = [_region_interval(reg, v) for v in tube.variables[:3]]
                if any(iv is None for iv in ivs) or not isinstance(reg, fm.Box):
                    continue
                for e in _box_edges([iv[0] for iv in ivs], [iv[1] for iv in ivs]):
                    ax3.plot(e[:, 0], e[:, 1], e[:, 2], color=color[name], lw=1.2)
            ax3.set_xlabel(v0), ax3.set_ylabel(v1), ax3.set_zlabel(v2)
        ax3.set_title("3-D view", fontsize=9)
    ttl = title or (f"{tube.shape} tube, {tube.basis.kind} degree {tube.basis.degree} x "
                    f"{tube.basis.segments}, certified margin {tube.margin:.3g}")
    if ref is not None:
        ttl += ", reference" + "".join(f" {k.replace('_', ' ')} {ref[k]:.3g}" for k in ("robustness", "peak_input_ratio")
                                        if isinstance(ref.get(k), (int, float)))
    if spec is not None:
        ttl += "\n" + str(spec.formula)
    fig.suptitle(ttl, fontsize=9)
    fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=110)
        plt.close(fig)
    return fig
