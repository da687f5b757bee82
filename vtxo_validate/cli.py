"""Command-line interface: ``vtxo-validate cases`` and ``vtxo-validate run``.

Exit codes follow pytest's: 0 success, 1 a threshold violated, 2 a usage or
input error (one-line reason on stderr), 3 an internal error.
"""

import argparse
import sys
import time
import traceback
from pathlib import Path

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERNAL = 0, 1, 2, 3


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        self.print_usage(sys.stderr)
        print(f"vtxo-validate: error: {message}", file=sys.stderr)
        sys.exit(EXIT_USAGE)


def _parser():
    p = _Parser(prog="vtxo-validate",
                description="Validate the VTXO linear relative-motion model against nonlinear truth.")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    pc = sub.add_parser("cases", help="list the case registry")
    pc.add_argument("--cases", metavar="DIR", help="case directory (default: the built-in registry)")
    pr = sub.add_parser("run", help="run cases and write results")
    pr.add_argument("case_ids", nargs="*", metavar="CASE_ID", help="cases to run (default: all)")
    pr.add_argument("--cases", metavar="DIR", help="case directory (default: the built-in registry)")
    pr.add_argument("--out", metavar="DIR", default="results", help="output directory (default: results)")
    pr.add_argument("--no-figures", action="store_true", help="skip the figures")
    return p


def _cmd_cases(args):
    import numpy as np

    from .registry import load_registry
    cases = load_registry(args.cases)
    w = max(len(c.case_id) for c in cases)
    print(f"{'case_id':<{w}}  {'sep0_km':>8}  {'sma_km':>9}  {'ecc':>6}  {'inc_deg':>7}  "
          f"{'orbits':>6}  {'gate_%':>6}")
    for c in cases:
        print(f"{c.case_id:<{w}}  {np.linalg.norm(c.separation_km):8.3f}  "
              f"{c.elements['sma_km']:9.1f}  {c.elements['ecc']:6.4f}  "
              f"{float(c.elements['inc_deg']):7.2f}  {c.orbits:6g}  {c.max_error_percent:6g}")
    print(f"{len(cases)} cases in {len({c.source_file for c in cases})} files")
    return EXIT_OK


def _cmd_run(args):
    from .engine import run_cases
    from .registry import load_registry, select
    from .results import manifest, now_utc, summary_row, write_case, write_json, write_summary

    cases = select(load_registry(args.cases), args.case_ids)
    out = Path(args.out)
    started = now_utc()
    t0 = time.perf_counter()
    results, rows = [], []
    for r in run_cases(cases):
        write_case(out, r)
        rows.append(summary_row(r))
        results.append(r)
    compute_s = time.perf_counter() - t0
    write_summary(out / "summary.csv", rows)
    figures = []
    if not args.no_figures:
        from .plots import family_figures
        fams = {}
        for r in results:
            fams.setdefault(r["case"].family, []).append(r)
        for fam, rs in fams.items():
            figures += [str(p.relative_to(out)) for p in family_figures(fam, rs, out / "figures")]
    settings = {"cases_dir": str(Path(args.cases).resolve()) if args.cases else "built-in",
                "selected": list(args.case_ids), "figures": figures,
                "compute_s": round(compute_s, 3)}
    write_json(out / "manifest.json", manifest(cases, started, now_utc(), settings))

    w = max(len(r["case_id"]) for r in rows)
    print(f"{'case_id':<{w}}  {'final_sep_km':>12}  {'max_err_%':>9}  {'final_err_%':>11}  "
          f"{'gate_%':>6}  result")
    for r in rows:
        print(f"{r['case_id']:<{w}}  {r['final_separation_km']:12.3f}  {r['max_error_percent']:9.4f}  "
              f"{r['final_error_percent']:11.4f}  {r['threshold_percent']:6g}  "
              f"{'pass' if r['passed'] else 'FAIL'}")
    n_fail = sum(not r["passed"] for r in rows)
    print(f"{len(rows)} cases, {len(rows) - n_fail} passed, {n_fail} failed "
          f"({compute_s:.2f} s compute); results in {out}/")
    return EXIT_FAILED if n_fail else EXIT_OK


def main(argv=None):
    args = _parser().parse_args(argv)
    from .registry import RegistryError
    try:
        if args.command == "cases":
            return _cmd_cases(args)
        return _cmd_run(args)
    except RegistryError as exc:
        print(f"vtxo-validate: {len(exc.problems)} problem(s) in the case files:", file=sys.stderr)
        for p in exc.problems:
            print(f"  {p}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("vtxo-validate: interrupted", file=sys.stderr)
        return EXIT_INTERNAL
    except Exception:  # noqa: BLE001 - the last line of defence: report, exit 3
        traceback.print_exc()
        print("vtxo-validate: internal error (exit 3); please report it with the trace above",
              file=sys.stderr)
        return EXIT_INTERNAL
