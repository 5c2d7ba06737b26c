"""Benchmark: the PNG plots of one results file (``orchestrator.outputs.plots.plot_results``).

Times ``plot_results`` on ``RESULTS`` (a ``results.h5``; make one with ``python -m orchestrator
run --out DIR``, the shipped default case) ``--repeat`` times after a first call that includes
matplotlib's import, and prints the wall and CPU time of each call, their minimum and median.
With ``--against REV`` it loads ``orchestrator/outputs/plots.py`` of the git revision REV as a
second module and alternates the two in this one process (same file, same load), then prints
the ratio of the medians this / REV; ``--profile`` adds a cProfile of one warm call (top
``--top`` functions by cumulative and by own time).

    python tests/benchmarks/bench_plots.py out/paper_5_1_longitudinal/results.h5 --repeat 5
    python tests/benchmarks/bench_plots.py RESULTS --repeat 5 --against main
    python tests/benchmarks/bench_plots.py RESULTS --profile

Machine load changes the absolute figures: compare the ratios of one run (the load is printed).
"""
from __future__ import annotations

import argparse
import importlib.util
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path[:0] = [str(ROOT)]

from orchestrator.outputs import plots  # noqa: E402


def at_revision(rev, folder):
    """``orchestrator/outputs/plots.py`` as it is at git revision ``rev``, imported as a module of
    the package (its relative imports resolve to the present ``orchestrator.outputs``)."""
    src = subprocess.run(["git", "-C", str(ROOT), "show", f"{rev}:orchestrator/outputs/plots.py"],
                         check=True, capture_output=True, text=True).stdout
    path = Path(folder) / "plots_at_revision.py"
    path.write_text(src)
    spec = importlib.util.spec_from_file_location("orchestrator.outputs._plots_at_revision", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def timed(module, h5, out):
    """Wall and CPU time (s) of one ``plot_results`` call, and the number of files written."""
    tic, cpu = time.perf_counter(), time.process_time()
    written = module.plot_results(h5, out)
    return time.perf_counter() - tic, time.process_time() - cpu, len(written)


def summary(name, runs):
    wall, cpu = [r[0] for r in runs], [r[1] for r in runs]
    print(f"  {name}: wall " + ", ".join(f"{x:.3f}" for x in wall)
          + f" s; min {min(wall):.3f}, median {statistics.median(wall):.3f}; CPU min "
          f"{min(cpu):.3f}, median {statistics.median(cpu):.3f} ({runs[0][2]} files)")
    return statistics.median(wall), statistics.median(cpu)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("results", type=Path, help="a results.h5")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--against", metavar="REV", help="alternate with plots.py of this git revision")
    ap.add_argument("--profile", action="store_true", help="cProfile one warm call")
    ap.add_argument("--top", type=int, default=30)
    args = ap.parse_args()
    if not args.results.is_file():
        sys.exit(f"bench_plots: {args.results}: no such results file")
    with tempfile.TemporaryDirectory() as tmp:
        modules = {"this": plots}
        if args.against:
            modules[args.against] = at_revision(args.against, tmp)
        outs = {name: Path(tmp) / f"out{k}" for k, name in enumerate(modules)}
        for out in outs.values():
            out.mkdir()
        first = timed(plots, args.results, outs["this"])
        print(f"{args.results}; load {os.getloadavg()}; first call (with matplotlib's import) "
              f"{first[0]:.3f} s wall")
        runs = {name: [] for name in modules}
        for _ in range(args.repeat):
            for name, module in modules.items():
                runs[name].append(timed(module, args.results, outs[name]))
        med = {name: summary(name, r) for name, r in runs.items()}
        if args.against:
            (w, c), (w0, c0) = med["this"], med[args.against]
            print(f"ratio this / {args.against} of the medians: wall {w / w0:.3f}, CPU {c / c0:.3f}")
        if args.profile:
            profile(args, outs["this"])


def profile(args, out):
    import cProfile
    import pstats

    prof = cProfile.Profile()
    prof.enable()
    plots.plot_results(args.results, out)
    prof.disable()
    pstats.Stats(prof).sort_stats("cumulative").print_stats(args.top)
    pstats.Stats(prof).sort_stats("tottime").print_stats(args.top)


if __name__ == "__main__":
    main()
