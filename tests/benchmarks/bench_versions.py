"""Benchmark: the default case (without plots) under two or more checkouts of undex-cosim, in turn.

Each checkout runs the shipped default case warm (its FMUs built, numba's cache and the
boundary-element operator filled by one run first), in a fresh process of its own, alternating
checkout by checkout ``--repeat`` times; an environment of its own can be given per checkout (a
thread count, say). Prints per run the wall time of ``run_case``, the timed loop, the CPU time of
the process and the master's per-step timers (ms), then the medians and their ratios to the first
checkout: a before/after comparison taken in one run, so that the machine's load falls on both.

    python tests/benchmarks/bench_versions.py before=/path/to/old/checkout after=.
    python tests/benchmarks/bench_versions.py old=../v1 new=. new2=.:OPENBLAS_NUM_THREADS=2

A checkout is ``label=path`` or ``label=path:VAR=value[,VAR=value]``; each label gets its own
FMU cache below ``--cache`` (default: a temporary folder).
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

#: the master's timers of the time loop
LOOP = ("fluid", "structure", "parallel", "mapping", "exchange", "output")


def child(root, cache):
    """One warm run of the default case from the checkout ``root``; prints its timings as JSON."""
    sys.path[:0] = [root]
    from orchestrator.run.case import load_case
    from orchestrator.run.runner import run_case

    out = tempfile.mkdtemp()
    case = load_case("paper_5_1_longitudinal", output_dir=out).replace({"output.plots": False})
    tic, cpu = time.perf_counter(), time.process_time()
    s = run_case(case, cache=cache, progress=False)
    wall, cpu = time.perf_counter() - tic, time.process_time() - cpu
    t = s["timers"]
    print(json.dumps(dict(wall=wall, cpu=cpu, status=s["status"], loop=sum(t.get(k, 0.0) for k in LOOP),
                          per_step={k: t.get(k, 0.0) / s["steps"] * 1e3 for k in LOOP})))


def _spec(text):
    label, _, rest = text.partition("=")
    path, _, env = rest.partition(":")
    extra = dict(kv.split("=", 1) for kv in env.split(",") if kv)
    return label, str(Path(path).resolve()), extra


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("checkouts", nargs="*", help="label=path[:VAR=value,...]")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--cache", default=None, help="folder of the per-label FMU caches")
    ap.add_argument("--child", nargs=2, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        return child(*args.child)
    base = Path(args.cache or tempfile.mkdtemp())
    specs = [_spec(c) for c in args.checkouts]

    def run(label, path, extra):
        cache = base / label
        env = dict(os.environ, UNDEX_CACHE=str(cache), **extra)
        p = subprocess.run([sys.executable, __file__, "--child", path, str(cache / "fmus")], env=env,
                           capture_output=True, text=True, check=True)
        return json.loads(p.stdout.strip().splitlines()[-1])

    for spec in specs:                   # warm: builds, numba's cache, the BEM operator
        run(*spec)
    res = {label: [] for label, _, _ in specs}
    for r in range(args.repeat):
        for spec in specs:
            d = run(*spec)
            assert d["status"] == "completed", d
            res[spec[0]].append(d)
            per = ", ".join(f"{k} {v:.3f}" for k, v in d["per_step"].items() if v)
            print(f"{r} {spec[0]:>12}: run {d['wall']:.2f} s, timed loop {d['loop']:.2f} s, CPU {d['cpu']:.2f} s; "
                  f"per step ms: {per}; load {os.getloadavg()[0]:.2f}", flush=True)
    med = {k: {q: statistics.median(d[q] for d in v) for q in ("wall", "loop", "cpu")} for k, v in res.items()}
    first = specs[0][0]
    for label, m in med.items():
        print(f"median {label:>12}: run {m['wall']:.2f} s, timed loop {m['loop']:.2f} s, CPU {m['cpu']:.2f} s; "
              f"ratio to {first}: run {m['wall'] / med[first]['wall']:.3f}, loop "
              f"{m['loop'] / med[first]['loop']:.3f}, CPU {m['cpu'] / med[first]['cpu']:.3f}")


if __name__ == "__main__":
    main()
