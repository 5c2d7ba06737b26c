"""Benchmark: the coupled time loop of the default case, serial against parallel.

Runs the shipped default case (``paper_5_1_longitudinal``, or ``--case``) to ``--end`` once to build
the FMUs and warm numba's cache, then, in one process and alternating, ``--repeat`` times each of
``sequence = "fluid_first"`` (serial) and ``"parallel"`` (both units stepping at once), without
plots. Prints per run the co-simulation wall time (the time loop: setup and post-processing
excluded), the per-step cost of each phase (master timers), the ratio parallel / serial of the
medians, and the largest difference of each probe history relative to its peak; then the time of
the plots of the last run's results.

    python tests/benchmarks/bench_time_loop.py [--end 2e-3] [--repeat 3]
    python tests/benchmarks/bench_time_loop.py --profile [--sequence parallel]   # cProfile, top 25
    python tests/benchmarks/bench_time_loop.py --element-size 0.05               # the coarse mesh

``--profile`` runs once warm under cProfile and prints the run's phases (FMU builds and checks,
set-up, the timed loop, the rest) and the top functions of the master's thread and of each unit's
worker thread (the units' doSteps run there; a profile of the master's thread alone shows them as
waits). Every run also prints its phases and the process's CPU time (all threads), steadier
than the wall time on a loaded machine.

    python tests/benchmarks/bench_time_loop.py --element-size 0.05               # the coarse mesh

Machine load changes the absolute figures: compare the ratios of one run (print ``uptime``).
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path[:0] = [str(ROOT), str(ROOT / "tests")]

from orchestrator.outputs.results import open_results  # noqa: E402
from orchestrator.run.case import load_case  # noqa: E402
from orchestrator.run.runner import run_case  # noqa: E402


def run(name, sequence, end, cache, out, *, plots=False, element_size=None):
    case = load_case(name, output_dir=out)
    ch = {"coupling.sequence": sequence, "time.end": end, "output.plots": plots,
          "output.snapshots": [s for s in load_case(name).output.snapshots if s <= end]}
    if element_size:          # a coarser capped cylinder (as tests/regression/cylinder.py)
        ch["structure.mesh"] = {"generator": "capped_cylinder", "length": 1.2, "radius": 0.1,
                                "element_size": element_size}
    case = case.replace(ch)
    summary = run_case(case, cache=cache, progress=False)
    assert summary["status"] == "completed", summary["message"]
    with open_results(summary["results"]) as f:
        probes = {k: f["probes"][k][:] for k in f["probes"] if "p_inc" not in k}
    return summary, probes


def compare(args, cache):
    import numpy as np

    print(f"{args.case} to {args.end:.3g} s; load: {os.getloadavg()}")
    with tempfile.TemporaryDirectory() as tmp:
        run(args.case, "fluid_first", args.end, cache, Path(tmp) / "warm", element_size=args.element_size)
        walls = {"fluid_first": [], "parallel": []}
        probes = {}
        for r in range(args.repeat):
            for seq in walls:
                tic, cpu = time.perf_counter(), time.process_time()
                summary, probes[seq] = run(args.case, seq, args.end, cache, Path(tmp) / f"{seq}{r}",
                                           element_size=args.element_size)
                wall, cpu = time.perf_counter() - tic, time.process_time() - cpu
                t = summary["timers"]
                loop = sum(t[k] for k in LOOP)
                walls[seq].append(loop)
                n = summary["steps"]
                per = ", ".join(f"{k} {t[k] / n * 1e3:.3f}" for k in LOOP)
                phases = ", ".join(f"{k} {v:.2f}" for k, v in _phases(summary).items())
                print(f"  {seq:12s} run {r}: timed loop {loop:.2f} s, run_case {wall:.2f} s "
                      f"(CPU {cpu:.2f} s; {phases}); per step ms: {per}")
        med = {k: statistics.median(v) for k, v in walls.items()}
        print(f"median timed loop: serial {med['fluid_first']:.2f} s, parallel {med['parallel']:.2f} s, "
              f"ratio {med['parallel'] / med['fluid_first']:.3f}")
        for k, ref in probes["fluid_first"].items():
            d = np.abs(probes["parallel"][k] - ref).max() / np.abs(ref).max()
            print(f"  {k:12s} max |parallel - serial| / peak {d:.2e}")
        from orchestrator.outputs.plots import plot_results
        last = Path(tmp) / f"parallel{args.repeat - 1}"
        times = []
        for r in range(args.repeat + 1):        # the first includes matplotlib's import
            tic = time.perf_counter()
            plot_results(last / "results.h5", last)
            times.append(time.perf_counter() - tic)
        print("plots of one run: " + ", ".join(f"{x:.2f}" for x in times) + f" s (min "
              f"{min(times[1:]):.2f}, median {statistics.median(times[1:]):.2f}; bench_plots.py "
              "compares them with another revision's)")


def _phases(summary):
    """The run's wall time split into its phases (s): what ``run_case`` spent before the time loop
    (FMU builds and checks, opening, set-up), in the loop, and after it (post-processing)."""
    t = summary["timers"]
    loop = sum(t[k] for k in LOOP)
    return {"build": summary["build_time"], "setup": t["setup"], "loop (timed)": loop,
            "rest": summary["wall_time"] - summary["build_time"] - t["setup"] - loop}


#: the master's timers of the time loop
LOOP = ("fluid", "structure", "parallel", "mapping", "exchange", "output")


def profile(args, cache):
    """cProfile of one warm run, every thread (the units step in worker threads): the master's
    thread and the workers' listed apart, top ``--top`` by own time."""
    import cProfile
    import pstats
    import threading

    workers = []

    def start_worker_profile(*_):       # the first event of a new thread: profile it from here
        sys.setprofile(None)
        prof = cProfile.Profile()
        workers.append((threading.current_thread().name, prof))
        prof.enable()

    with tempfile.TemporaryDirectory() as tmp:
        run(args.case, args.sequence, args.end, cache, Path(tmp) / "warm", element_size=args.element_size)
        main_prof = cProfile.Profile()
        threading.setprofile(start_worker_profile)
        main_prof.enable()
        summary, _ = run(args.case, args.sequence, args.end, cache, Path(tmp) / "prof",
                         element_size=args.element_size)
        main_prof.disable()
        threading.setprofile(None)
    print(f"{args.case} to {args.end:.3g} s, {args.sequence}, under cProfile; load: {os.getloadavg()}")
    print("phases (s): " + ", ".join(f"{k} {v:.2f}" for k, v in _phases(summary).items()))
    print("master thread, by cumulative time:")
    pstats.Stats(main_prof).sort_stats("cumulative").print_stats(args.top)
    print("master thread, by own time:")
    pstats.Stats(main_prof).sort_stats("tottime").print_stats(args.top)
    for name, prof in workers:
        if name.startswith("undex-"):
            print(f"worker thread {name}:")
            pstats.Stats(prof).sort_stats("tottime").print_stats(args.top)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--case", default="paper_5_1_longitudinal")
    ap.add_argument("--end", type=float, default=2e-3)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--profile", action="store_true")
    ap.add_argument("--sequence", default="fluid_first")
    ap.add_argument("--top", type=int, default=25, help="--profile: functions listed per thread")
    ap.add_argument("--element-size", type=float, default=None,
                    help="capped-cylinder element size (0.05: the coarse regression mesh)")
    args = ap.parse_args()
    cache = os.environ.get("UNDEX_CACHE") or tempfile.mkdtemp()
    return profile(args, cache) if args.profile else compare(args, cache)


if __name__ == "__main__":
    main()
