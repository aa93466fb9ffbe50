"""python -m stt_rl.tubes synth FILE -o tube.json [--shape rect|ball] [--basis ...] [--plot tube.png]
python -m stt_rl.tubes plan CONFIG -o tube.json [--plot tube.png] [--dwell S [--slack F]] [--set KEY=VALUE ...]
python -m stt_rl.tubes verify TUBE.json FILE [--dt DT]
python -m stt_rl.tubes plot TUBE.json [FILE] -o fig.png

FILE is a spec file or a training config (with an inline [spec] or spec.path). Settings come
from its flat [tube] table (the SynthesisSettings fields: shape, eta, segments, dt, ...), for a
training config after what it implies (the environment's dt, spec.until), then from the
command line (--set KEY=VALUE for any setting; VALUE is JSON, a TOML literal or a bare word).

plan makes the tube a training run of CONFIG would plan for its system (``stt_rl.plan.plan_tube``:
a reference within tube.input_fraction of the input set, a certified tube around it), whatever
its tube.path says, so that the config can then load the file (tube.path) instead of planning at
every run. Its --set KEY=VALUE is a config override: a [tube] key (margin_share=0.2) or
section.key (run.seed=1, the planner's seed). As in training (tube.dwell, tube.dwell_slack) the
reference is planned for the spec with every eventuality held for S seconds (default one env
step) and met before the last share F (default 0.5) of its window (``stt_rl.plan.dwell``:
F[a,b] phi -> F[a, b - F (b - a) - S] G[0,S] phi), so that it does not touch a goal at one
sample, just in time; the tube is certified for the spec itself. Where no plan meets the
stronger version, the spec itself is planned for (a note says so). --dwell S and --slack F set
the two (--dwell 0: plan for the spec alone).

Exit status: 0 on success (verify: the tube is valid), 1 when verify finds the tube not valid,
2 on an error: one line on stderr naming the file and key, or the option, and what was expected.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
import time
from pathlib import Path

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib


from stt_rl.stl.errors import SpecError

from .errors import TubeFileError, TubeInfeasibleError, TubeSettingsError, TubeSizeError, TubeTimeoutError
from .settings import SETTING_KEYS
from .source import SourceError, read_source
from .tubefile import load

__all__ = ["main"]

_FIGURE_TYPES = (".png", ".pdf", ".svg", ".jpg", ".jpeg", ".eps", ".ps", ".tif", ".tiff", ".webp")


class CliError(Exception):
    """A user error, already worded: printed as one line, exit status 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        raise CliError(f"{self.prog}: {message}")


def _positive(text: str) -> float:
    try:
        x = float(text)
    except ValueError:
        x = math.nan
    if not (math.isfinite(x) and x > 0):
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return x


def _integer(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None


def _value(text: str):
    """A setting's value from the command line: JSON, else a TOML literal, else the bare word."""
    try:
        return json.loads(text)
    except ValueError:
        pass
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def _parser() -> argparse.ArgumentParser:
    ap = _Parser(prog="python -m stt_rl.tubes", description=__doc__,
                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True, parser_class=_Parser)
    s = sub.add_parser("synth", help="synthesize a tube for a spec")
    s.add_argument("spec", metavar="FILE", help="spec file or training config")
    s.add_argument("-o", "--out", required=True, help="tube JSON to write")
    s.add_argument("--shape", choices=["rect", "ball"])
    s.add_argument("--variables", help="comma-separated tube variables")
    s.add_argument("--basis", choices=["bspline", "bernstein"])
    s.add_argument("--degree", type=_integer)
    s.add_argument("--segments", type=_integer)
    s.add_argument("--eta", type=_value, help="minimum width/radius: a number or JSON {var: width}")
    s.add_argument("--dt", type=_positive, help="sampling period (s) the guarantee is for")
    s.add_argument("--time-limit", type=_positive, help="MILP time limit (s)")
    s.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="any other setting, e.g. --set smoothness=0.1")
    s.add_argument("--plot", help="also write a figure")
    q = sub.add_parser("plan", help="plan a tube that a training config's system can track")
    q.add_argument("config", metavar="CONFIG", help="training config (its env is the system)")
    q.add_argument("-o", "--out", required=True, help="tube JSON to write")
    q.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="a config override: a [tube] key, or section.key (run.seed=1)")
    q.add_argument("--plot", help="also write a figure (the tube, the reference and its input)")
    q.add_argument("--dwell", type=float, default=None, metavar="S",
                   help="plan for every eventuality held S seconds (tube.dwell; default one env step, "
                        "0: off); the tube is certified for the spec")
    q.add_argument("--slack", type=float, default=None, metavar="F",
                   help="plan for every eventuality met before the last share F of its window "
                        "(tube.dwell_slack; default 0.5)")
    v = sub.add_parser("verify", help="certified margin of a tube for a spec")
    v.add_argument("tube")
    v.add_argument("spec", metavar="FILE", help="spec file or training config")
    v.add_argument("--dt", type=_positive, help="sampling period (s); default: the tube's")
    p = sub.add_parser("plot", help="figure of a tube")
    p.add_argument("tube")
    p.add_argument("spec", metavar="FILE", nargs="?", help="spec file or training config")
    p.add_argument("-o", "--out", required=True, help="figure to write (.png, .pdf, .svg, ...)")
    return ap


def _check_out(path: str, option: str, figure: bool = False) -> None:
    """Refuse, before any work, an output path that cannot be written."""
    p = Path(path)
    if path.endswith(("/", os.sep)) or p.is_dir():
        raise CliError(f"{option} {path}: is a directory; expected a file path")
    if figure and p.suffix.lower() not in _FIGURE_TYPES:
        raise CliError(f"{option} {path}: unknown figure type {p.suffix or '(none)'!r}; expected "
                       f"one of {', '.join(_FIGURE_TYPES)}")
    parent = p.parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise CliError(f"{option} {path}: {parent} is not a directory")
    if not os.access(parent, os.W_OK) or (p.exists() and not os.access(p, os.W_OK)):
        raise CliError(f"{option} {path}: not writable")


def _overrides(a) -> tuple[dict, dict]:
    """Settings given on the command line, and the option that gave each."""
    kw, origin = {}, {}
    for k in ("shape", "basis", "degree", "segments", "eta", "dt", "time_limit"):
        val = getattr(a, k)
        if val is not None:
            kw[k], origin[k] = val, "--" + k.replace("_", "-")
    if a.variables is not None:
        names = [x.strip() for x in a.variables.split(",") if x.strip()]
        if not names:
            raise CliError(f"--variables {a.variables!r}: expected comma-separated variable names")
        kw["variables"], origin["variables"] = names, "--variables"
    for item in a.set:
        key, eq, val = item.partition("=")
        key = key.strip().replace("-", "_")
        if not eq or not key:
            raise CliError(f"--set {item}: expected KEY=VALUE, e.g. --set smoothness=0.1")
        if key not in SETTING_KEYS:
            raise CliError(f"--set {item}: unknown setting {key!r}; valid settings: {', '.join(SETTING_KEYS)}")
        kw[key], origin[key] = _value(val.strip()), f"--set {item}"
    return kw, origin


def _settings_error(e: TubeSettingsError, origin: dict, src) -> CliError:
    key = e.key.split(".")[0].split("[")[0]
    if key in origin:
        return CliError(f"{origin[key]}: {e.message}")
    return CliError(f"{src.path}: key 'tube.{e.key}': {e.message}")


def _save(tube, path: str) -> None:
    try:
        tube.save(path)
    except OSError as e:
        raise CliError(f"-o {path}: cannot write: {e.strerror or e}") from None


def _figure(tube, spec, path: str, option: str) -> None:
    from .plot import plot_tube  # matplotlib: only when a figure is asked for

    try:
        plot_tube(tube, spec, path)
    except OSError as e:
        raise CliError(f"{option} {path}: cannot write: {e.strerror or e}") from None


def _synth(a) -> int:
    from .synthesize import synthesize  # the MILP stack: not for verify or plot

    _check_out(a.out, "-o")
    if a.plot:
        _check_out(a.plot, "--plot", figure=True)
    kw, origin = _overrides(a)
    src = read_source(a.spec)
    try:
        st = src.settings.replace(**kw)
    except TubeSettingsError as e:
        raise _settings_error(e, origin, src) from None
    t0 = time.perf_counter()
    try:
        tube = synthesize(src.spec, st)
    except TubeSettingsError as e:
        raise _settings_error(e, origin, src) from None
    except (TubeSizeError, TubeInfeasibleError, TubeTimeoutError) as e:
        raise CliError(f"{src.path}: {e}") from None
    except ValueError as e:  # a spec that synthesis cannot use (regions, initial set, windows)
        raise CliError(f"{src.path}: {e}") from None
    dt_total = time.perf_counter() - t0
    _save(tube, a.out)
    m = tube.meta["synthesis"]
    print(f"{a.out}: {tube}")
    print(f"solve {m['time_solve_s']:.3f} s (build {m['time_build_s']:.3f} s, verify "
          f"{m['time_verify_s']:.3f} s, total {dt_total:.3f} s); {m['binaries']} binaries, "
          f"{m['constraints']} constraints; certified margin {tube.margin:.4g}")
    if not m["optimal"]:
        print(f"note: the solver stopped at its time limit ({tube.meta['synthesis']['settings']['time_limit']:g} s) "
              "with this tube; a longer --time-limit may find a larger margin")
    if a.plot:
        _figure(tube, src.spec, a.plot, "--plot")
        print(f"figure: {a.plot}")
    return 0


def _plan(a) -> int:
    from stt_rl import task  # the run's assembly and the planner: only for plan

    _check_out(a.out, "-o")
    if a.plot:
        _check_out(a.plot, "--plot", figure=True)
    if a.dwell is not None and not (math.isfinite(a.dwell) and a.dwell >= 0):
        raise CliError(f"--dwell {a.dwell:g}: expected seconds >= 0 (0: off)")
    if a.slack is not None and not 0.0 <= a.slack < 1.0:
        raise CliError(f"--slack {a.slack:g}: expected a share in [0, 1)")
    overrides = [f"tube.{k}={v!r}" for k, v in (("dwell", a.dwell), ("dwell_slack", a.slack)) if v is not None]
    for item in a.set:
        key, eq, val = item.partition("=")
        key = key.strip().replace("-", "_")
        if not eq or not key or not val.strip():
            raise CliError(f"--set {item}: expected KEY=VALUE, e.g. --set margin_share=0.2 or --set run.seed=1")
        key = key if "." in key else f"tube.{key}"
        overrides.append(f"{key}={val.strip()}")
    t0 = time.perf_counter()
    try:
        cfg = task.load_config(a.config, overrides)
        cfg = dataclasses.replace(cfg, tube=dataclasses.replace(cfg.tube, path=None, plan=True))
        spec = task.spec_of(cfg)
        env_cfg = task.env_config(cfg, spec)
        tube = task.tube_of(cfg, spec, env_cfg.dt, env_cfg)
    except task.USER_ERRORS as e:
        raise CliError(f"{a.config}: {task.error_line(e)}") from None
    dt_total = time.perf_counter() - t0
    _save(tube, a.out)
    ref, pl = tube.meta["reference"], tube.meta["plan"]
    print(f"{a.out}: {tube}")
    print(f"reference: robustness {ref['robustness']:.4g}, peak input {ref['peak_input_ratio']:.3f} of the "
          f"limit (at most {ref['input_fraction']:g}); certified margin {tube.margin:.4g}; MILP "
          f"{pl['time_milp_s']:.1f} s, plan {pl['time_plan_s']:.1f} s, tracker {pl.get('time_tracker_s', 0.0):.1f} s, "
          f"tube {pl['time_tube_s']:.1f} s (total {dt_total:.1f} s)")
    if "tracker" in ref:
        tr = ref["tracker"]
        print(f"tracker: TVLQR gains ({tr.get('gains', 'range')} weights) x {tr['scale']:g} (worst robustness from "
              f"{tr['starts']} starts of the initial set: " + ", ".join(f"x {c}: {w:.3g}" for c, w in tr["worst"].items())
              + ")")
    if a.plot:
        _figure(tube, spec, a.plot, "--plot")
        print(f"figure: {a.plot}")
    return 0


def _tube_for(a, src):
    tube = load(a.tube)
    if src is not None:
        extra = [v for v in tube.variables if v not in src.spec.variables]
        if extra:
            raise CliError(f"{a.tube}: the tube constrains {extra}, which are not variables of the "
                           f"spec in {src.path} {list(src.spec.variables)}: it is another spec's tube")
    return tube


def _verify(a) -> int:
    from .verify import verify

    src = read_source(a.spec)
    tube = _tube_for(a, src)
    try:
        m = verify(tube, src.spec, dt=a.dt)
    except TubeSettingsError as e:
        raise CliError(f"{'--dt' if e.key == 'dt' and a.dt is not None else a.tube}: {e.message}") from None
    except ValueError as e:
        raise CliError(f"{a.tube}: {e}") from None
    print(f"certified margin {m:.6g} ({'valid' if m > 0 else 'NOT valid'})")
    return 0 if m > 0 else 1


def _plot(a) -> int:
    _check_out(a.out, "-o", figure=True)
    src = read_source(a.spec) if a.spec else None
    tube = _tube_for(a, src)
    _figure(tube, None if src is None else src.spec, a.out, "-o")
    print(f"figure: {a.out}")
    return 0


def main(argv=None) -> int:
    """The tubes CLI (see the module doc); returns the exit status."""
    try:
        a = _parser().parse_args(argv)
        return {"synth": _synth, "plan": _plan, "verify": _verify, "plot": _plot}[a.cmd](a)
    except SystemExit as e:  # --help
        return int(e.code or 0)
    except (CliError, SourceError, TubeFileError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except SpecError as e:  # the first line names the file, line, column and key
        print(f"error: {str(e).splitlines()[0]}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
