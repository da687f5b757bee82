"""Command-line interface: ``vtxo-validate cases | run | gate | compare | report | analyze``.

Exit codes follow pytest's: 0 success, 1 a threshold violated, 2 a usage or
input error (one-line reason on stderr), 3 an internal error.
"""

import argparse
import os
import sys
import traceback
from pathlib import Path

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERNAL = 0, 1, 2, 3


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        self.print_usage(sys.stderr)
        print(f"vtxo-validate: error: {message}", file=sys.stderr)
        sys.exit(EXIT_USAGE)


def _positive_int(s):
    try:
        v = int(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {s!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {v}")
    return v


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
    pr.add_argument("--jobs", type=_positive_int, default=os.cpu_count() or 1, metavar="N",
                    help="local worker processes (default: the number of CPUs; 1 runs in this process)")
    pr.add_argument("--scheduler", metavar="ADDRESS",
                    help="run the batches on a Dask distributed cluster, e.g. tcp://host:8786 "
                         "(needs the [dask] extra)")
    pr.add_argument("--batch-size", type=_positive_int, default=None, metavar="N",
                    help="cases per batch (default 100); batches are the unit of work and of resume")
    pr.add_argument("--summary-only", action="store_true",
                    help="keep only summary.csv and checks.csv: no per-case files, no figures")
    g = pr.add_mutually_exclusive_group()
    g.add_argument("--progress", dest="progress", action="store_true", default=None,
                   help="show a progress bar (default: on a terminal, off in CI)")
    g.add_argument("--no-progress", dest="progress", action="store_false")
    pg = sub.add_parser("gate", help="check a finished run against its thresholds")
    pg.add_argument("run_dir", metavar="RUN_DIR")
    pg.add_argument("--junit", metavar="FILE", help="write a JUnit XML report")
    pg.add_argument("--summary-md", metavar="FILE", help="write a markdown table (CI step summary)")
    pm = sub.add_parser("compare", help="compare two runs, or a run against the committed baselines")
    pm.add_argument("runs", nargs="+", metavar="RUN", help="RUN_A RUN_B, or one RUN with --baseline")
    pm.add_argument("--out", metavar="DIR", default="compare", help="output directory (default: compare)")
    pm.add_argument("--baseline", action="store_true",
                    help="check RUN's error curves against the baseline curves; exit 1 on a regression")
    pm.add_argument("--baseline-dir", metavar="DIR", default="results/baseline",
                    help="baseline curves (default: results/baseline)")
    pm.add_argument("--update-baseline", action="store_true",
                    help="with --baseline: rewrite the baseline curves from RUN")
    pp = sub.add_parser("report", help="write a self-contained HTML report of a finished run")
    pp.add_argument("run_dir", metavar="RUN_DIR")
    pp.add_argument("--out", metavar="FILE", help="output file (default: RUN_DIR/report.html)")
    from vtxo_validate.deltav.cli import add_parser as add_analyze
    add_analyze(sub, _Parser)
    return p


def _cmd_analyze(args):
    from vtxo_validate.deltav.cli import run
    return run(args)


def _cmd_report(args):
    from vtxo_validate.verdicts.report import write_report
    path, n_fail = write_report(args.run_dir, args.out)
    print(f"report: {path} ({'all cases pass' if not n_fail else f'{n_fail} case(s) fail'})")
    return EXIT_OK


def _cmd_compare(args):
    from vtxo_validate.store import RunError
    from vtxo_validate.verdicts.compare import baseline_check, compare_runs
    if args.update_baseline and not args.baseline:
        raise RunError("--update-baseline goes with --baseline: `compare --baseline RUN --update-baseline`")
    if args.baseline:
        if len(args.runs) != 1:
            raise RunError(f"--baseline takes one run, got {len(args.runs)}: `compare --baseline RUN`")
        regressions, _ = baseline_check(args.runs[0], args.baseline_dir, update=args.update_baseline)
        return EXIT_FAILED if regressions else EXIT_OK
    if len(args.runs) != 2:
        raise RunError(f"compare takes two runs, got {len(args.runs)}: `compare RUN_A RUN_B`")
    compare_runs(args.runs[0], args.runs[1], args.out)
    return EXIT_OK


def _cmd_gate(args):
    from vtxo_validate.verdicts.gate import gate
    return EXIT_FAILED if gate(args.run_dir, junit=args.junit, summary_md=args.summary_md) else EXIT_OK


def _cmd_cases(args):
    import numpy as np

    from vtxo_validate.cases.registry import load_registry
    cases = load_registry(args.cases)
    w = max(len(c.case_id) for c in cases)
    print(f"{'case_id':<{w}}  {'sep0_km':>8}  {'sma_km':>9}  {'ecc':>6}  {'inc_deg':>7}  "
          f"{'orbits':>6}  {'gate_%':>6}")
    for c in cases:
        print(f"{c.case_id:<{w}}  {np.linalg.norm(c.separation_km):8.3f}  "
              f"{c.elements['sma_km']:9.1f}  {c.elements['ecc']:6.4f}  "
              f"{float(c.elements['inc_deg']):7.2f}  {c.orbits:6g}  {c.max_error_percent:6g}")
    print(f"{len(cases)} cases in {len({c.source_file for c in cases})} files")
    for a in load_registry(args.cases, analysis=True):
        print(f"analysis family {a.family} (orbit {a.orbit}, {a.orbits:g} orbits, focal "
              f"{a.analysis['focal_m']:g} m): `vtxo-validate analyze ... --family {a.family}`")
    return EXIT_OK


def _cmd_run(args):
    from vtxo_validate.cases.registry import load_registry, select
    from vtxo_validate.run.campaign import BATCH_SIZE, make_executor, plan, progress_default, run_campaign
    from vtxo_validate.store import manifest, now_utc, read_csv_rows, write_json

    cases = select(load_registry(args.cases), args.case_ids)
    out = Path(args.out)
    batch_size = args.batch_size or BATCH_SIZE
    started = now_utc()
    progress = progress_default() if args.progress is None else args.progress
    executor, workers, close = make_executor(args.jobs, args.scheduler,
                                             n_batches=len(plan(cases, batch_size)))
    try:
        stats = run_campaign(cases, out, executor=executor, workers=workers, batch_size=batch_size,
                             summary_only=args.summary_only, progress=progress)
    finally:
        close()
    figures = []
    if not (args.no_figures or args.summary_only):
        from vtxo_validate.plots import run_figures
        fams = {}
        for c in cases:
            fams.setdefault(c.family, []).append(c.case_id)
        figures = run_figures(out, fams)
    settings = {"cases_dir": str(Path(args.cases).resolve()) if args.cases else "built-in",
                "selected": list(args.case_ids), "figures": figures,
                "summary_only": bool(args.summary_only), "batch_size": batch_size,
                "executor": f"dask:{args.scheduler}" if args.scheduler else
                ("in-process" if executor is None else f"process-pool:{workers}"),
                "batches": stats["batches"], "computed_batches": stats["computed_batches"],
                "reused_batches": stats["reused_batches"], "compute_s": round(stats["compute_s"], 3)}
    write_json(out / "manifest.json", manifest(cases, started, now_utc(), settings))

    n = stats["cases"]
    if n <= 60:  # a table for a registry; a large campaign gets only the counts
        rows = read_csv_rows(out / "summary.csv")
        w = max(len(r["case_id"]) for r in rows)
        print(f"{'case_id':<{w}}  {'final_sep_km':>12}  {'max_err_%':>9}  {'final_err_%':>11}  "
              f"{'gate_%':>6}  result")
        for r in rows:
            print(f"{r['case_id']:<{w}}  {float(r['final_separation_km']):12.3f}  "
                  f"{float(r['max_error_percent']):9.4f}  {float(r['final_error_percent']):11.4f}  "
                  f"{float(r['threshold_percent']):6g}  {'pass' if r['passed'] == 'True' else 'FAIL'}")
    n_fail = stats["failed"]
    reuse = f", {stats['reused_batches']} of {stats['batches']} batches reused" if stats["reused_batches"] else ""
    print(f"{n} cases, {n - n_fail} passed, {n_fail} failed "
          f"({stats['compute_s']:.2f} s compute{reuse}); results in {out}/")
    return EXIT_FAILED if n_fail else EXIT_OK


def main(argv=None):
    args = _parser().parse_args(argv)
    from vtxo_validate.cases.registry import RegistryError
    from vtxo_validate.store import RunError
    commands = {"cases": _cmd_cases, "run": _cmd_run, "gate": _cmd_gate, "compare": _cmd_compare,
                "report": _cmd_report, "analyze": _cmd_analyze}
    try:
        return commands[args.command](args)
    except RunError as exc:
        print(f"vtxo-validate {args.command}: {exc}", file=sys.stderr)
        return EXIT_USAGE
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
