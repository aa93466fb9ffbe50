"""Run the whole benchmark suite: ``python -m benchmarks`` (or ``python benchmarks/run_all.py``).

    python -m benchmarks                       # every benchmark, full size
    python -m benchmarks --quick               # smoke mode: each benchmark's --quick (the tests run this)
    python -m benchmarks --only stl_robustness,tube_synthesis
    python -m benchmarks --skip sac_throughput --results-dir /tmp/bench

Each benchmark is a module ``benchmarks/<name>.py`` with ``main(argv) -> dict`` that also writes a
JSON. The runner calls ``main`` in this process (``--subprocess``: one interpreter per benchmark),
passes ``--quick`` in smoke mode and ``--out RESULTS_DIR/<name>[_quick].json`` to those whose
parser takes ``--out``, and collects what each returns (or, failing that, the JSON it wrote). A
benchmark that is not there yet is reported as missing; one that raises is reported as failed,
with the error: neither stops the suite. The suite writes ``suite[_quick].json`` (every result, with
the machine, the package versions and the device) and ``suite[_quick].md`` (one table: status,
time and the headline numbers of each).

The head-to-head with Stable-Baselines3 (sb3_head_to_head) runs only when named:
``python -m benchmarks --only sb3_head_to_head`` (it needs torch, stable-baselines3, gymnasium).

Per-benchmark extra arguments: ``--args NAME="--flag value"`` (repeatable). In quick mode
sac_throughput gets ``--skip-brax`` (brax's trainer needs its own virtual environment).
"""
from __future__ import annotations

import argparse
import contextlib
import importlib
import io
import json
import math
import os
import platform
import shlex
import subprocess
import sys
import time
import traceback
from pathlib import Path
from typing import Any, Sequence

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
if str(ROOT) not in sys.path:  # python benchmarks/run_all.py
    sys.path.insert(0, str(ROOT))

# The suite, in order (issue 7): cheap and independent first, training last.
BENCHMARKS = ("stl_robustness", "tube_synthesis", "tube_time", "env_throughput", "sac_throughput", "cost_model",
              "time_to_satisfaction", "spec_suite")
# Run only when named in --only: it needs the [h2h] extra (torch, stable-baselines3, gymnasium).
OPTIONAL = ("sb3_head_to_head",)
QUICK_EXTRA = {"sac_throughput": ["--skip-brax"]}


def _source(name: str) -> Path:
    """benchmarks/<name>.py, or a package's benchmarks/<name>/__init__.py."""
    pkg = HERE / name / "__init__.py"
    return pkg if pkg.is_file() else HERE / f"{name}.py"


def available() -> dict[str, bool]:
    return {name: _source(name).is_file() for name in BENCHMARKS + OPTIONAL}


def machine_info() -> dict:
    info: dict[str, Any] = {
        "host": platform.node(), "platform": platform.platform(), "machine": platform.machine(),
        "processor": platform.processor() or None, "cpu_count": os.cpu_count(),
        "python": platform.python_version(),
    }
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    info["cpu_model"] = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    try:
        info["loadavg"] = list(os.getloadavg())
    except OSError:
        pass
    versions = {}
    for mod in ("jax", "jaxlib", "numpy", "scipy", "flax", "optax", "brax", "mujoco", "orbax.checkpoint", "stt_rl"):
        try:
            m = importlib.import_module(mod)
            versions[mod] = getattr(m, "__version__", None)
        except Exception:
            versions[mod] = None
    info["versions"] = versions
    try:
        import jax

        devs = jax.devices()
        info["backend"] = jax.default_backend()
        info["devices"] = [f"{d.platform}:{getattr(d, 'device_kind', '?')}" for d in devs]
        info["device"] = f"{len(devs)} x {getattr(devs[0], 'device_kind', devs[0].platform)}"
    except Exception as e:  # pragma: no cover
        info["device"] = f"unknown ({type(e).__name__})"
    return info


def _takes(name: str, flag: str) -> bool:
    try:
        return flag in _source(name).read_text()
    except OSError:
        return False


def _argv(name: str, quick: bool, results_dir: Path, extra: Sequence[str]) -> tuple[list[str], Path | None]:
    argv: list[str] = []
    if quick:
        argv.append("--quick")
        argv += [a for a in QUICK_EXTRA.get(name, []) if _takes(name, a)]
    out = None
    if _takes(name, "--out"):
        out = results_dir / f"{name}{'_quick' if quick else ''}.json"
        argv += ["--out", str(out)]
    argv += list(extra)
    return argv, out


def _jsonable(x):
    """A JSON-able copy: numpy/jax scalars and arrays become numbers and lists, NaN becomes None."""
    try:
        import numpy as np
    except ImportError:  # pragma: no cover
        np = None
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, float):
        return None if not math.isfinite(x) else x
    if np is not None:
        if isinstance(x, np.generic):
            return _jsonable(x.item())
        if hasattr(x, "__array__") and not isinstance(x, (str, bytes)):
            return _jsonable(np.asarray(x).tolist())
    if x is None or isinstance(x, (bool, int, str)):
        return x
    return str(x)


def run_one(name: str, *, quick: bool, results_dir: Path, extra: Sequence[str] = (), subprocess_: bool = False,
            timeout: float | None = None) -> dict:
    """Run benchmark `name`; returns a record {name, status, wall_s, argv, out, result | error}."""
    rec: dict[str, Any] = {"name": name}
    if not _source(name).is_file():
        rec.update(status="missing", reason=f"benchmarks/{name}.py does not exist yet")
        return rec
    argv, out = _argv(name, quick, results_dir, extra)
    rec.update(argv=argv, out=str(out) if out else None)
    t0 = time.time()
    result, log = None, ""
    try:
        if subprocess_:
            script = ["-m", f"benchmarks.{name}"] if _source(name).name == "__init__.py" else [str(_source(name))]
            r = subprocess.run([sys.executable, *script, *argv], capture_output=True, text=True,
                               cwd=str(ROOT), timeout=timeout)
            log = (r.stdout + r.stderr)
            if r.returncode != 0:
                raise RuntimeError(f"exit status {r.returncode}: {log[-2000:]}")
        else:
            mod = importlib.import_module(f"benchmarks.{name}")
            if not hasattr(mod, "main"):
                raise AttributeError(f"benchmarks/{name}.py has no main(argv)")
            buf = io.StringIO()
            with contextlib.redirect_stdout(_Tee(buf, sys.stdout)):
                try:
                    result = mod.main(argv)
                except SystemExit as e:  # an argparse error or sys.exit inside main
                    if e.code not in (0, None):
                        raise RuntimeError(f"exited with status {e.code}") from None
            log = buf.getvalue()
    except Exception as e:
        rec.update(status="failed", wall_s=time.time() - t0, error=f"{type(e).__name__}: {e}"[:4000],
                   traceback=traceback.format_exc()[-4000:])
        return rec
    rec["wall_s"] = time.time() - t0
    # What it wrote: the --out we gave, or (a benchmark may rename it, e.g. add _quick) whatever
    # <name>*.json appeared in the results folder during the run.
    written = sorted((f for f in results_dir.glob(f"{name}*.json") if f.stat().st_mtime >= t0 - 1),
                     key=lambda f: f.stat().st_mtime)
    rec["written"] = [str(f) for f in written]
    if out is not None and not out.is_file():
        out = written[-1] if written else None
        rec["out"] = str(out) if out else None
    if not isinstance(result, dict) and out is not None and out.is_file():
        try:
            result = json.loads(out.read_text())
        except ValueError as e:
            rec.update(status="failed", error=f"unreadable {out}: {e}")
            return rec
    if not isinstance(result, dict):
        result = {"stdout_tail": log[-4000:]}
    rec.update(status="ok", result=_jsonable(result))
    return rec


class _Tee(io.TextIOBase):
    def __init__(self, *streams):
        self.streams = streams

    def write(self, s):
        for st in self.streams:
            st.write(s)
        return len(s)

    def flush(self):
        for st in self.streams:
            st.flush()


# --------------------------------------------------------------------------- headline numbers


def _walk(x, path=()):
    if isinstance(x, dict):
        for k, v in x.items():
            yield from _walk(v, path + (str(k),))
    elif isinstance(x, list):
        for i, v in enumerate(x[:64]):
            yield from _walk(v, path + (str(i),))
    else:
        yield path, x


_HEADLINE_KEYS = ("steps_per_s", "sps", "updates_per_s", "median_s", "warm_median_s", "speedup",
                  "time_to_satisfaction_s", "time_to_satisfaction_median_s", "satisfaction", "per_s", "ms")


def headline(result: dict, limit: int = 6) -> str:
    """A few numbers of a result for the table: a 'summary' dict if the benchmark gives one, else
    the first numeric leaves whose key looks like a rate or a time."""
    if not isinstance(result, dict):
        return ""
    summ = result.get("summary")
    if isinstance(summ, dict):
        items = [(k, v) for k, v in summ.items() if isinstance(v, (int, float, str)) and not isinstance(v, bool)]
        return "; ".join(f"{k} {_num(v)}" for k, v in items[:limit])
    picks = []
    for path, v in _walk(result):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not path:
            continue
        if any(h in path[-1] for h in _HEADLINE_KEYS):
            label = "/".join(p for p in path[-3:] if not p.isdigit()) or path[-1]
            ctx = _context(result, path)
            picks.append(f"{ctx}{label} {_num(v)}")
        if len(picks) >= limit:
            break
    return "; ".join(picks)


def _context(result, path):
    """A name for the row a number comes from (its list element's 'name'/'case'/'env'/'spec')."""
    node, name = result, ""
    for p in path[:-1]:
        node = node[int(p)] if isinstance(node, list) else node.get(p) if isinstance(node, dict) else None
        if isinstance(node, dict):
            for k in ("name", "case", "env", "spec", "trainer", "config"):
                if isinstance(node.get(k), str):
                    name = node[k]
                    break
    return f"{name}: " if name else ""


def _num(v):
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, int):
        return f"{v:,}"
    return str(v)


def markdown(suite: dict) -> str:
    m = suite["machine"]
    v = m.get("versions", {})
    lines = [
        f"# Benchmark suite{' (quick)' if suite['quick'] else ''}",
        "",
        f"- command: `{suite['command']}`",
        f"- when: {suite['started']}, {suite['wall_s']:.1f} s in all",
        f"- machine: {m.get('cpu_model') or m.get('processor') or m.get('machine')}, {m.get('cpu_count')} cores, "
        f"{m.get('platform')}" + (f", load {m['loadavg'][0]:.2f}" if m.get("loadavg") else ""),
        f"- device: {m.get('device')} (jax backend {m.get('backend')})",
        f"- versions: python {m.get('python')}, " + ", ".join(f"{k} {val}" for k, val in v.items() if val),
        "",
        "| benchmark | status | wall (s) | results | headline |",
        "|---|---|---:|---|---|",
    ]
    for r in suite["benchmarks"]:
        wall = f"{r['wall_s']:.1f}" if "wall_s" in r else ""
        if r["status"] == "ok":
            note = headline(r.get("result", {}))
        elif r["status"] == "missing":
            note = r.get("reason", "")
        else:
            note = (r.get("error") or "").splitlines()[0][:200] if r.get("error") else ""
        out = r.get("out") or ""
        if out and Path(out).resolve().is_relative_to(ROOT):
            out = os.path.relpath(out, ROOT)
        lines.append(f"| {r['name']} | {r['status']} | {wall} | {out} | {note.replace('|', '/')} |")
    return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> dict:
    p = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    p.add_argument("--quick", action="store_true", help="smoke mode: pass --quick to every benchmark")
    p.add_argument("--only", default="", help="comma list of benchmarks to run (default: all)")
    p.add_argument("--skip", default="", help="comma list of benchmarks to leave out")
    p.add_argument("--results-dir", default=str(HERE / "results"), help="where the JSONs and suite.md go")
    p.add_argument("--args", action="append", default=[], metavar='NAME="ARGS"',
                   help="extra arguments for one benchmark, e.g. sac_throughput=\"--envs turtlebot\"")
    p.add_argument("--subprocess", action="store_true", help="run each benchmark in its own interpreter")
    p.add_argument("--timeout", type=float, default=None, help="per benchmark (with --subprocess), seconds")
    p.add_argument("--list", action="store_true", help="list the benchmarks and whether each exists")
    a = p.parse_args(argv)
    have = available()
    if a.list:
        for n, ok in have.items():
            print(f"{n:24s} {'present' if ok else 'missing'}")
        return {"benchmarks": have}
    only = [s for s in a.only.split(",") if s]
    skip = [s for s in a.skip.split(",") if s]
    unknown = sorted(set(only + skip) - set(BENCHMARKS + OPTIONAL))
    if unknown:
        p.error(f"unknown benchmark(s) {unknown}; the suite has {', '.join(BENCHMARKS)}")
    extra: dict[str, list[str]] = {}
    for s in a.args:
        name, _, rest = s.partition("=")
        if name not in BENCHMARKS + OPTIONAL:
            p.error(f"--args {s!r}: unknown benchmark {name!r}")
        extra.setdefault(name, []).extend(shlex.split(rest))
    names = [n for n in BENCHMARKS + OPTIONAL if (n in only if (only or n in OPTIONAL) else True) and n not in skip]
    results_dir = Path(a.results_dir)
    results_dir.mkdir(parents=True, exist_ok=True)
    started = time.strftime("%Y-%m-%dT%H:%M:%S%z")
    t0 = time.time()
    records = []
    for name in names:
        print(f"== {name}{' (quick)' if a.quick else ''}", file=sys.stderr, flush=True)
        rec = run_one(name, quick=a.quick, results_dir=results_dir, extra=extra.get(name, ()),
                      subprocess_=a.subprocess, timeout=a.timeout)
        status = rec["status"] + (f" in {rec['wall_s']:.1f} s" if "wall_s" in rec else "")
        print(f"== {name}: {status}" + (f": {rec.get('error') or rec.get('reason')}" if rec["status"] != "ok" else ""),
              file=sys.stderr, flush=True)
        records.append(rec)
    suite = {
        "schema": "stt-rl/benchmark-suite", "schema_version": 1,
        "command": "python -m benchmarks " + " ".join(shlex.quote(x) for x in (argv if argv is not None else sys.argv[1:])),
        "started": started, "wall_s": time.time() - t0, "quick": a.quick,
        "machine": machine_info(), "benchmarks": records,
        "counts": {s: sum(r["status"] == s for r in records) for s in ("ok", "missing", "failed")},
    }
    stem = "suite_quick" if a.quick else "suite"
    (results_dir / f"{stem}.json").write_text(json.dumps(_jsonable(suite), indent=1) + "\n")
    md = markdown(suite)
    (results_dir / f"{stem}.md").write_text(md)
    print(md)
    print(f"wrote {results_dir / (stem + '.json')} and {results_dir / (stem + '.md')}", file=sys.stderr)
    return suite


if __name__ == "__main__":
    s = main()
    sys.exit(1 if s.get("counts", {}).get("failed") else 0)
