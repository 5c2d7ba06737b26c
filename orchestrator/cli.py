"""Command line: ``undex run|build|check|cases`` (also ``python -m orchestrator``).

Exit codes: 0 success; 1 a unit failed during the run (results so far are saved); 2 bad input
(case file, FMU, mesh, parameter: the message names it); 130 interrupted.
"""
from __future__ import annotations

import argparse
import sys

DEFAULT_CASE = "paper_5_1_longitudinal"


def _parser():
    ap = argparse.ArgumentParser(prog="undex", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="build the FMUs a case needs and run it")
    r.add_argument("case", nargs="?", default=DEFAULT_CASE,
                   help=f"case file or shipped case name (default {DEFAULT_CASE})")
    r.add_argument("--out", help="output folder (default: the case's [output] dir)")
    r.add_argument("--cache", help="FMU cache folder (default ~/.cache/undex-cosim/fmus or $UNDEX_CACHE)")
    r.add_argument("--no-plots", action="store_true", help="do not write PNG plots")
    r.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                   help="progress bar (default: when stderr is a terminal)")
    b = sub.add_parser("build", help="build (or reuse) the FMUs of a case")
    b.add_argument("case")
    b.add_argument("--cache")
    b.add_argument("--force", action="store_true", help="rebuild even when unchanged")
    c = sub.add_parser("check", help="check that an FMU fulfils a contract role")
    c.add_argument("fmu")
    c.add_argument("--role", required=True, choices=["structure", "fluid"])
    sub.add_parser("cases", help="list the shipped cases")
    return ap


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    from interface.check import FMUFileError

    from .case import CaseError
    from .fmu import UnitError, UnitInputError
    from .implicit import CouplingError
    from .run import ContractError, StabilityError

    try:
        if args.cmd == "check":
            from interface.check import check_fmu
            rep = check_fmu(args.fmu, args.role)
            print(rep.text())
            return 0 if rep.ok else 2
        if args.cmd == "cases":
            from .case import load_case, shipped_cases
            for name, path in sorted(shipped_cases().items()):
                print(f"{name:32s} {load_case(path).description}")
            return 0
        from .case import load_case
        if args.cmd == "build":
            from .run import build_case
            case = load_case(args.case)
            for role, p in build_case(case, args.cache, force=args.force).items():
                print(f"{role}: {p}")
            return 0
        from .run import install_stop_handlers, run_case
        case = load_case(args.case, output_dir=args.out)
        install_stop_handlers()
        summary = run_case(case, cache=args.cache, progress=args.progress,
                           plots=False if args.no_plots else None)
        print(f"{case.name}: {summary['steps']} steps in {summary['wall_time']:.1f} s "
              f"-> {summary['results']}")
        for p in summary.get("plots", []):
            print(f"  plot: {p}")
        return 0
    except (CaseError, ContractError, StabilityError, CouplingError, FMUFileError, UnitInputError,
            FileNotFoundError) as exc:
        # bad input: the message names the file, key, FMU or variable
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except UnitError as exc:
        print(f"error: {exc}", file=sys.stderr)
        if getattr(args, "cmd", "") == "run":
            print("results written so far are kept in the output folder", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("interrupted; results written so far are kept", file=sys.stderr)
        return 130
    except Exception as exc:  # a build failure or a bug: still no traceback for build errors
        from fmus.build import BuildError
        if isinstance(exc, BuildError):
            print(f"error: {exc}", file=sys.stderr)
            return 2
        raise


if __name__ == "__main__":
    sys.exit(main())
