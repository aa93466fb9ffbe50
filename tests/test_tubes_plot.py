"""The tube figure with a planned reference: the reference's tube variables inside the tube
panels, and a panel of the input over its limit with the peak marked (synthetic tubes)."""
import json

import matplotlib
import numpy as np
import pytest

matplotlib.use("Agg")

from stt_rl.tubes import Basis, Tube, TubeFileError, load  # noqa: E402
from stt_rl.tubes.__main__ import main  # noqa: E402
from stt_rl.tubes.plot import input_ratio, plot_tube  # noqa: E402

B = Basis("bspline", 3, 10, 5.0)


def _tube(shape="rect", ref=None):
    n = B.n_coef
    c = np.stack([np.linspace(1, 8, n), np.linspace(1, 2, n)], 1)
    meta = {"dt": 0.1} if ref is None else {"dt": 0.1, "reference": ref}
    if shape == "rect":
        return Tube.from_numpy("rect", ("x", "y"), B, (c - 0.5, c + 0.5), 0.2, meta)
    return Tube.from_numpy("ball", ("x", "y"), B, (c, np.full(n, 0.6)), 0.2, meta)


def _reference(kind="box", steps=50):
    t = np.linspace(0, 5, steps + 1)
    states = np.stack([1 + 7 * t / 5, 1 + t / 5, np.zeros_like(t)], 1)
    u = np.stack([np.sin(t[:-1]), 0.5 * np.cos(t[:-1])], 1)
    u[17] = [1.8, 0.0]   # the peak: 1.8 over a limit of 2 -> 0.9 (box, mid 0); ||u|| / 2.5 = 0.72 (ball)
    s = ({"kind": "box", "low": [-2.0, -1.0], "high": [2.0, 1.0]} if kind == "box"
         else {"kind": "ball", "radius": 2.5, "dim": 2})
    return {"t": t.tolist(), "state_names": ["x", "y", "theta"], "states": states.tolist(),
            "inputs": u.tolist(), "input_set": s, "peak_input_ratio": 0.9, "robustness": 0.3}


def test_input_ratio_box_and_ball():
    t, r, labels = input_ratio(_reference("box"))
    assert r.shape == (50, 2) and len(labels) == 2 and t[0] == 0 and t[-1] == pytest.approx(4.9)
    assert r.max() == pytest.approx(0.9) and np.argmax(r[:, 0]) == 17
    np.testing.assert_allclose(r[:, 1], np.abs(0.5 * np.cos(t)) / 1.0 * (np.arange(50) != 17))
    t, r, labels = input_ratio(_reference("ball"))
    assert r.shape == (50, 1) and r[17, 0] == pytest.approx(1.8 / 2.5)


@pytest.mark.parametrize("shape,kind", [("rect", "box"), ("ball", "ball")])
def test_plot_draws_the_reference_and_the_input_panel(shape, kind):
    ref = _reference(kind)
    fig = plot_tube(_tube(shape, ref))
    axes = fig.get_axes()
    # x, y panels, the input panel, the 2-D view and the 3-D view
    assert len(axes) == 5
    x_panel, input_panel = axes[0], axes[2]
    lines = {ln.get_label(): ln for ln in x_panel.get_lines()}
    np.testing.assert_allclose(lines["reference"].get_ydata(), np.asarray(ref["states"])[:, 0])
    assert input_panel.get_ylabel() == "input / limit"
    peak = 0.9 if kind == "box" else 0.72
    texts = [t.get_text() for t in input_panel.texts]
    assert any(f"peak {peak:.3g} at t = 1.7 s" in t for t in texts), texts
    ratios = [ln for ln in input_panel.get_lines() if ln.get_label() not in ("limit",) and len(ln.get_xdata()) == 50]
    assert len(ratios) == (2 if kind == "box" else 1)
    assert max(float(np.max(ln.get_ydata())) for ln in ratios) == pytest.approx(peak)
    assert "reference robustness 0.3" in fig._suptitle.get_text()
    import matplotlib.pyplot as plt
    plt.close(fig)


def test_plot_without_reference_has_no_input_panel():
    fig = plot_tube(_tube("rect"))
    assert len(fig.get_axes()) == 4
    assert all(ax.get_ylabel() != "input / limit" for ax in fig.get_axes())
    import matplotlib.pyplot as plt
    plt.close(fig)


def test_tube_file_with_reference_round_trips_and_plots(tmp_path, capsys):
    path = tmp_path / "t.json"
    _tube("ball", _reference("ball")).save(path)
    tube = load(path)
    assert tube.meta["reference"]["input_set"]["radius"] == 2.5
    fig = tmp_path / "t.png"
    assert main(["plot", str(path), "-o", str(fig)]) == 0
    assert fig.stat().st_size > 10_000


@pytest.mark.parametrize("edit,key", [
    (lambda r: r.pop("states"), "reference.states"),
    (lambda r: r.update(states=r["states"][:-1]), "reference.states"),
    (lambda r: r.update(inputs=r["inputs"][:-2]), "reference.inputs"),
    (lambda r: r.update(input_set={"kind": "box", "low": [1, 1], "high": [0, 2]}), "reference.input_set"),
    (lambda r: r.update(input_set={"kind": "ball", "radius": 2.0, "dim": 3}), "reference.input_set.dim"),
    (lambda r: r.update(input_set={"kind": "hex"}), "reference.input_set"),
    (lambda r: r.update(t=list(reversed(r["t"]))), "reference.t"),
    (lambda r: r.update(robustness="high"), "reference.robustness"),
])
def test_malformed_reference_is_a_tube_file_error(tmp_path, edit, key):
    d = _tube("rect").to_dict()
    ref = _reference("box")
    edit(ref)
    d["reference"] = ref
    path = tmp_path / "t.json"
    path.write_text(json.dumps(d))
    with pytest.raises(TubeFileError) as e:
        load(path)
    assert e.value.key == key and str(path) in str(e.value)


def test_older_reference_notes_are_kept_and_not_drawn(tmp_path):
    d = _tube("rect").to_dict()
    d["reference"] = {"script": "experiments/tubes/x.py", "moves": [1, 2]}
    path = tmp_path / "t.json"
    path.write_text(json.dumps(d))
    tube = load(path)
    assert tube.meta["reference"]["moves"] == [1, 2]
    fig = plot_tube(tube)
    assert len(fig.get_axes()) == 4
    import matplotlib.pyplot as plt
    plt.close(fig)
