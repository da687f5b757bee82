"""Command-line interface: ``vtxo-validate cases | run | gate | compare | report | analyze``.

A thin layer over the Python API (:mod:`vtxo_validate.api`). Exit codes: 0
success, 1 a threshold or regression violated, 2 a usage or input error (a
one-line reason on stderr), 3 an internal error (a bug: the trace is
printed), 130 interrupted by Ctrl-C (SIGINT), 143 terminated (SIGTERM). An
interrupted run keeps its finished batches; the same command resumes it.

Only argparse is imported at start-up; each command imports what it needs,
so ``vtxo-validate --help`` answers at once.
"""

import argparse
import sys
import traceback
from pathlib import Path

from vtxo_validate.argtypes import HELP as _HELP
from vtxo_validate.argtypes import address, positive_int, positive_number
from vtxo_validate.errors import InputError

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERNAL = 0, 1, 2, 3
EXIT_SIGINT, EXIT_SIGTERM = 130, 143


class Terminated(BaseException):
    """SIGTERM, raised in the main thread like KeyboardInterrupt for SIGINT."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        self.print_usage(sys.stderr)
        from vtxo_validate.terminal import suggestion
        print(f"vtxo-validate: error: {message}{suggestion(self, message)}", file=sys.stderr)
        sys.exit(EXIT_USAGE)



def _version():
    from vtxo_validate._version import __version__
    return __version__


class _Version(argparse.Action):
    def __init__(self, option_strings, dest, **kw):
        super().__init__(option_strings, dest, nargs=0, help="print the version and exit")

    def __call__(self, parser, namespace, values, option_string=None):
        print(f"vtxo-validate {_version()}")
        parser.exit()


def _parser():
    p = _Parser(prog="vtxo-validate",
                description="Validate the VTXO linear relative-motion model against nonlinear truth.")
    p.add_argument("--version", action=_Version)
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    pc = sub.add_parser("cases", help="list the case registry")
    pc.add_argument("--cases", metavar="DIR", help="case directory (default: the built-in registry)")
    sub.add_parser("models", help="list the models under test this installation can find")
    pr = sub.add_parser("run", help="run cases and write results")
    pr.add_argument("case_ids", nargs="*", metavar="CASE_ID", help="cases to run (default: all)")
    pr.add_argument("--cases", metavar="DIR", help="case directory (default: the built-in registry)")
    pr.add_argument("--out", metavar="DIR", default=None,
                    help="output directory (default: results/latest, beside the committed results/baseline; "
                         "with --last-failed RUN, RUN-last-failed)")
    pr.add_argument("--last-failed", metavar="RUN",
                    help="rerun exactly RUN's failing cases (each model's, each failing draw alone, judged by its "
                         "own thresholds) from RUN's case files, into a new directory (pytest's --lf)")
    pr.add_argument("--no-figures", action="store_true", help="skip the figures")
    pr.add_argument("--model", action="append", metavar="NAME", dest="models",
                    help="model under test for every case, in place of the case files' [model] names; repeatable "
                         "(`vtxo-validate models` lists them; module:attribute loads your own)")
    pr.add_argument("--jobs", type=positive_int, default=None, metavar="N",
                    help="local worker processes (default: the number of CPUs, or 1 for a campaign too small to repay "
                         "a pool's 1 s start-up; at most the number of CPUs; 1 runs in this process)")
    pr.add_argument("--max-steps", type=positive_number, default=2_000_000, metavar="N",
                    help="refuse a case whose estimated truth integrator steps exceed N (default 2e6, "
                         "about a minute of one core)")
    pr.add_argument("--scheduler", metavar="ADDRESS", type=address,
                    help="run the batches on a Dask distributed cluster, e.g. tcp://host:8786 "
                         "(needs the [dask] extra)")
    pr.add_argument("--batch-size", type=positive_int, default=None, metavar="N",
                    help="cases per batch (default 100); batches are the unit of work and of resume")
    pr.add_argument("--summary-only", action="store_true",
                    help="keep only summary.csv and checks.csv: no per-case files, no figures")
    pr.add_argument("--every-draw", action="store_true",
                    help="keep every dispersed draw's time series (default: a dispersed family keeps those of its "
                         "failing draws and of its 10 worst per model)")
    g = pr.add_mutually_exclusive_group()
    g.add_argument("--progress", dest="progress", action="store_true", default=None,
                   help="show a progress bar (default: on a terminal, off in CI)")
    g.add_argument("--no-progress", dest="progress", action="store_false")
    pg = sub.add_parser("gate", help="check a finished run against its thresholds")
    pg.add_argument("run_dir", metavar="RUN_DIR")
    pg.add_argument("--junit", metavar="FILE", help="write a JUnit XML report")
    pg.add_argument("--summary-md", metavar="FILE", help="write a markdown table (CI step summary)")
    pg.add_argument("--verbose", "-v", action="store_true", help="list every case, not only the failing ones")
    pm = sub.add_parser("compare", help="compare two runs, or a run against the committed baselines")
    pm.add_argument("runs", nargs="+", metavar="RUN", help="RUN_A RUN_B, or one RUN with --baseline")
    pm.add_argument("--out", metavar="DIR", default=None,
                    help="output directory (default: compare); with --baseline, where its page baseline.html goes "
                         "(written only when given)")
    pm.add_argument("--baseline", action="store_true",
                    help="check RUN's error curves against the baseline curves; exit 1 on a regression")
    pm.add_argument("--baseline-dir", metavar="DIR", default=None,
                    help="baseline curves (default: the committed baselines shipped with the package)")
    pm.add_argument("--update-baseline", action="store_true",
                    help="with --baseline: rewrite the baseline curves from RUN")
    pp = sub.add_parser("report", help="write a self-contained HTML report of a finished run")
    pp.add_argument("run_dir", metavar="RUN_DIR")
    pp.add_argument("--out", metavar="FILE", help="output file (default: RUN_DIR/report.html)")
    pu = sub.add_parser("budget", help="split each case's model error into linearization, reference orbit and "
                        "differential forces")
    pu.add_argument("run_dir", metavar="RUN_DIR")
    pu.add_argument("--out", metavar="DIR", default="budget", help="output directory (default: budget)")
    pb = sub.add_parser("breakdown", help="the largest separation at which each model stays within a threshold")
    pb.add_argument("case_ids", nargs="*", metavar="CASE_ID",
                    help="cases (default: every case of the registry on the encke truth)")
    pb.add_argument("--cases", metavar="DIR", help="case directory (default: the built-in registry)")
    pb.add_argument("--threshold-percent", type=float, required=True, metavar="P",
                    help="the max error over the run allowed, %% of the separation")
    pb.add_argument("--orbits", type=float, default=4.0, metavar="N", help="orbits of each run (default 4)")
    pb.add_argument("--direction", action="append", metavar="D",
                    help="case (default), a named axis (apse, inplane, normal, ...), x,y,z or sphere:K; repeatable")
    pb.add_argument("--model", action="append", metavar="NAME", dest="models",
                    help="model (default: calhoun-shah); repeatable")
    pb.add_argument("--out", metavar="DIR", default="breakdown", help="output directory (default: breakdown)")
    pb.add_argument("--max-steps", type=positive_number, default=1e8, metavar="N",
                    help="refuse a breakdown whose estimated truth integrator steps exceed N (default 1e8, "
                         "a few minutes)")
    from vtxo_validate.maps.args import add_parser as add_map
    add_map(sub)
    from vtxo_validate.deltav.args import add_parser as add_analyze
    add_analyze(sub, _Parser)
    for name, sp in sub.choices.items():   # each command's --help: what it does, its exit codes, an example
        what, codes, example = _HELP[name]
        sp.description = what
        sp.epilog = f"exit codes:\n{codes}\n\nexample:\n  {example}"
        sp.formatter_class = argparse.RawDescriptionHelpFormatter
        for kid in (a for a in sp._actions if isinstance(a, argparse._SubParsersAction)):
            for k, ksp in kid.choices.items():
                ksp.epilog = f"exit codes:\n{codes}\n\nexample:\n  vtxo-validate {name} {k} --out analysis"
                ksp.formatter_class = argparse.RawDescriptionHelpFormatter
    p.subcommands = sub.choices
    return p




def _cmd_budget(args):
    from vtxo_validate.verdicts.budget import write_budget
    path, rows = write_budget(args.run_dir, args.out)
    by = {}
    for r in rows:
        by.setdefault((r["case_id"], r["model"]), {})[r["part"]] = r
    w = max(len(k[0]) for k in by)
    print("budget: max of each part, % of the separation (total = linearization + reference orbit + "
          "differential forces, vector sum)")
    print(f"  {'case_id':<{w}}  {'total':>9}  {'lineariz.':>9}  {'ref. orbit':>10}  {'diff. forces':>12}  sum check")
    for (cid, _), p in by.items():
        print(f"  {cid:<{w}}  {p['total']['max_percent']:9.4f}  {p['linearization']['max_percent']:9.4f}  "
              f"{p['reference_orbit']['max_percent']:10.4f}  {p['differential_forces']['max_percent']:12.4f}  "
              f"{p['sum_check']['max_percent']:.1e}")
    print(f"budget: wrote {path} and one figure per case in {path.parent}")
    return EXIT_OK


def _cmd_breakdown(args):
    import math
    import time

    import numpy as np

    import vtxo_validate as vv
    from vtxo_validate import models as zoo
    from vtxo_validate.store import check_output_dir, write_csv
    from vtxo_validate.verdicts.breakdown import COLUMNS, breakdown
    out = check_output_dir(args.out, "--out")
    cases = vv.load_cases(args.cases, ids=args.case_ids)
    if not args.case_ids:
        cases = [c for c in cases if c.truth_backend == "encke"]
    bases = list({c.base_case_id: c for c in cases}.values())
    if not bases:
        raise InputError("breakdown: no cases selected; name case ids or give --cases")
    specs = args.models or [zoo.DEFAULT]
    names = [zoo.get(n).name for n in specs]
    for n in specs:
        if any((any(c.kp_s2) or any(c.kd_s)) for c in bases) and not getattr(zoo.get(n), "supports_control", False):
            raise InputError(f"--model {n}: has no PD control and a selected case has gains")
    tic = time.perf_counter()
    rows, scans = breakdown(bases, specs, args.direction or ["case"], args.threshold_percent, args.orbits,
                            max_steps=args.max_steps)
    write_csv(out / "breakdown.csv", COLUMNS, rows)
    from vtxo_validate.plots import _save, plt
    fig, axes = plt.subplots(1, len(names), figsize=(5.5 * len(names), 4.5), squeeze=False)
    for ax, m in zip(axes[0], names):
        for (cid, mm, lab), (s, e) in scans.items():
            if mm == m and not lab.startswith("sphere:"):
                ax.loglog(s, np.where(np.isfinite(e) & (e > 0), e, np.nan), lw=1.0, label=f"{cid} ({lab})")
        ax.axhline(args.threshold_percent, color="k", lw=0.8, ls="--")
        ax.set_xlabel("separation (km)")
        ax.set_ylabel(f"max error over {args.orbits:g} orbits (%)")
        ax.set_title(m, fontsize=9)
        ax.grid(alpha=0.3, which="both")
        if len(scans) <= 30:
            ax.legend(fontsize=6)
    fig.tight_layout()
    _save(fig, out / "breakdown.png")
    w = max(len(r["case_id"]) for r in rows)
    print(f"breakdown: largest separation with max error <= {args.threshold_percent:g} % over {args.orbits:g} orbits")
    for r in rows:
        s = r["separation_km"]
        fig_s = f"{s * 1000:10.2f} m" if math.isfinite(s) else f"{'-':>12}"
        print(f"  {r['case_id']:<{w}}  {r['model']:<22} {r['direction']:<10} {fig_s}  {r['note']}")
    print(f"breakdown: {len(rows)} rows in {time.perf_counter() - tic:.1f} s; wrote {out / 'breakdown.csv'}, "
          f"{out / 'breakdown.png'}")
    return EXIT_OK


def _cmd_map(args):
    from vtxo_validate.maps.args import run
    return run(args)


def _cmd_analyze(args):
    from vtxo_validate.deltav.cli import run
    return run(args)


def _cmd_report(args):
    from vtxo_validate.verdicts.report import write_report
    path, verdict = write_report(args.run_dir, args.out)
    from vtxo_validate.terminal import width, wrap
    print(f"report: {Path(path).resolve().as_uri()}")
    for line in wrap(f"{verdict.word}: {verdict.text}", width(), first="        "):
        print(line)
    return EXIT_OK


def _cmd_compare(args):
    from vtxo_validate.store import RunError
    from vtxo_validate.verdicts.compare import baseline_check, compare_runs
    if args.update_baseline and not args.baseline:
        raise RunError("--update-baseline goes with --baseline: `compare --baseline RUN --update-baseline`")
    if args.baseline:
        if len(args.runs) != 1:
            raise RunError(f"--baseline takes one run, got {len(args.runs)}: `compare --baseline RUN`")
        from vtxo_validate._data import baseline_dir
        regressions, missing = baseline_check(args.runs[0], args.baseline_dir or baseline_dir(),
                                              update=args.update_baseline, out=args.out)
        return EXIT_FAILED if regressions or missing else EXIT_OK
    if len(args.runs) != 2:
        raise RunError(f"compare takes two runs, got {len(args.runs)}: `compare RUN_A RUN_B`")
    compare_runs(args.runs[0], args.runs[1], args.out or "compare")
    return EXIT_OK


def _cmd_gate(args):
    from vtxo_validate.verdicts.gate import gate
    return EXIT_FAILED if gate(args.run_dir, junit=args.junit, summary_md=args.summary_md,
                               verbose=args.verbose) else EXIT_OK


def _cmd_models(args):
    from vtxo_validate import models
    known = models.available()
    w = max(len(n) for n in known)
    for name, spec in sorted(known.items(), key=lambda kv: (kv[0] != models.DEFAULT, kv[0])):
        try:
            m = models.get(name)
            what = f"{m.description} [{m.source}]"
            if getattr(m, "options", None):
                what += "; options: " + ", ".join(f"{k} = {v!r}" for k, v in m.options.items())
        except InputError as exc:
            what = f"cannot load: {exc}"
        tag = " (default)" if name == models.DEFAULT else ("" if name in models.BUILTINS else f" ({spec})")
        print(f"{name:<{w}}  {what}{tag}")
    return 0


def _cmd_cases(args):
    import numpy as np

    from vtxo_validate.cases.dispersion import all_rejected, rejection_lines
    from vtxo_validate.cases.draws import CHECK_DRAWS, count, is_draws
    from vtxo_validate.cases.registry import load_registry
    every = load_registry(args.cases, analysis=None, lazy=True)
    cases = [c for c in every if is_draws(c) or c.analysis is None]
    if not cases and not every:
        raise InputError(f"--cases {args.cases}: no cases")
    # A dispersed family lists its median case per orbit, marked "mc<i>"; its
    # draws are built and checked here up to CHECK_DRAWS, and where they run beyond.
    rows, lines = [], []
    for c in cases:
        if not is_draws(c):
            rows.append((c.case_id, c))
            continue
        rows += [(f"{m.case_id}-mc0..{c.stop - 1}", m) for m in c.centre]
        if c.stop - c.start <= CHECK_DRAWS:
            built, rejected = c.build()
            if not built:
                raise InputError(all_rejected(c.source_file, c.stop - c.start, rejected[0]))
            lines += rejection_lines(c.family, rejected, c.stop - c.start, c.source_file)
        else:
            lines.append(f"{c.family}: {c.stop - c.start:,} draws, checked where they run (more than "
                         f"{CHECK_DRAWS:,}); {c.source_file}")
    w = max([len(i) for i, _ in rows] + [7])
    print(f"{'case_id':<{w}}  {'sep0_km':>8}  {'sma_km':>9}  {'ecc':>6}  {'inc_deg':>7}  "
          f"{'orbits':>6}  {'gate_%':>6}")
    for i, c in rows:
        print(f"{i:<{w}}  {np.linalg.norm(c.separation_km):8.3f}  "
              f"{c.elements['sma_km']:9.1f}  {c.elements['ecc']:6.4f}  "
              f"{float(c.elements['inc_deg']):7.2f}  {c.orbits:6g}  {c.max_error_percent:6g}")
    n_draws = sum(is_draws(c) for c in cases)
    print(f"{count(cases):,} cases in {len({c.source_file for c in cases})} files"
          + (f" ({count(cases) - (len(cases) - n_draws):,} of them drawn by [dispersion], listed at their medians)"
             if n_draws else ""))
    for line in lines:
        print(line)
    for a in (c for c in every if not is_draws(c) and c.analysis is not None):
        print(f"analysis family {a.family} (orbit {a.orbit}, {a.orbits:g} orbits, focal "
              f"{a.analysis['focal_m']:g} m): `vtxo-validate analyze ... --family {a.family}`")
    return EXIT_OK


def _cmd_run(args):
    import vtxo_validate as vv
    from vtxo_validate.pipeline.campaign import progress_default
    from vtxo_validate.pipeline.limits import cpu_count

    if args.last_failed:
        from vtxo_validate.verdicts.rerun import last_failed
        cases, args.out, note = last_failed(args.last_failed, args.out, args.case_ids, args.cases, args.models)
        from vtxo_validate.terminal import width, wrap
        for line in (x for part in note.split("\n") for x in wrap(part, width())):
            print(line)
        if not cases:
            return EXIT_OK
        args.models, args.cases = None, None
    args.out = args.out or "results/latest"
    cases = cases if args.last_failed else vv.load_cases(args.cases, ids=args.case_ids, lazy=True)
    if not cases:
        raise InputError(f"--cases {args.cases or 'built-in'}: no validation cases (only analysis "
                         "families?); add a case file with [[orbit]] tables, or use `vtxo-validate analyze`")
    ncpu = cpu_count()
    from vtxo_validate.terminal import count
    if args.jobs is not None and args.jobs > ncpu and not args.scheduler:
        print(f"vtxo-validate run: --jobs {args.jobs} capped at the {count(ncpu, 'CPU')} of this machine",
              file=sys.stderr)
    from vtxo_validate.cases.dispersion import rejections
    for line in rejections(cases):
        print(line, file=sys.stderr)
    from vtxo_validate.cases.draws import picked_note
    from vtxo_validate.terminal import width, wrap
    for note in picked_note(cases):  # draws picked by id: what they are, and how they are judged
        for line in wrap(note, width()):
            print(line)
    progress = progress_default() if args.progress is None else args.progress
    from vtxo_validate.pipeline.limits import DISK_NOTE_BYTES, disk_estimate
    size, what = disk_estimate(cases, args.summary_only, args.every_draw)
    if size > DISK_NOTE_BYTES:
        for line in wrap(f"vtxo-validate run: this run will write about {size / 1e6:,.0f} MB to {args.out}/ ({what}); "
                         "--summary-only writes none of the time series", width(sys.stderr)):
            print(line, file=sys.stderr)
    r = vv.run(cases, out=args.out, jobs=args.jobs, scheduler=args.scheduler, batch_size=args.batch_size,
               summary_only=args.summary_only, figures=not args.no_figures, progress=progress,
               max_steps=args.max_steps, selected=args.case_ids, cases_dir=args.cases, models=args.models,
               command=args.command_line, every_draw=args.every_draw)
    stats = r.stats
    n = stats["cases"]
    stat_families = any(c.gate_percentile is not None for c in cases)
    from vtxo_validate.cases.draws import is_draws
    cov_families = any((c.centre[0] if is_draws(c) else c).gate_covariance for c in cases)
    v = r.gate()
    if n <= 60:  # a table for a registry; a large campaign gets only the counts
        from vtxo_validate.verdicts.gate import run_table
        run_table(stats["first_rows"], v)
    from vtxo_validate.cases.dispersion import refusal_line, rejection_line
    files = {c.family: c.source_file for c in cases if is_draws(c)}
    for fam, f in (stats.get("families") or {}).items():
        if f["rejected"]:
            print(rejection_line(fam, f["rejected"], f["draws"], files.get(fam, "")), file=sys.stderr)
        for model, m in (f.get("refused") or {}).items():
            print(refusal_line(fam, model, m["count"], f["draws"], m["first"], files.get(fam, "")), file=sys.stderr)
    reuse = f", {stats['reused_batches']} of {stats['batches']} batches reused" if stats["reused_batches"] else ""
    from vtxo_validate.terminal import count, width, wrap
    for line in wrap(f"{count(n, 'case')} run ({stats['compute_s']:.2f} s compute{reuse}); {v.word}: {v.text}; "
                     f"results in {args.out}/", width()):
        print(line)
    from vtxo_validate.verdicts import hints
    for line in hints.lines(r.manifest, width()):
        print(line)
    small = [x["case_id"] for x in stats["first_rows"] if float(x["separation0_km"]) < hints.FLOOR_SEPARATION_KM]
    if small:
        for line in wrap(hints.floor_note(small), width(), first="hint: ", rest="      "):
            print(line)
    kept = (r.manifest.get("settings") or {}).get("draw_series")
    if isinstance(kept, dict) and kept:   # a dispersed family's series: its failing and worst draws only
        for line in wrap("time series kept: " + "; ".join(
                f"{g}: {k['kept']:,} ({k['failing']:,} failing, and the {k['worst']} worst)" for g, k in kept.items())
                + " (--every-draw keeps every draw's)", width()):
            print(line)
    if stat_families or cov_families:  # the families' statistics and the covariance groups, as gate prints them
        from vtxo_validate.verdicts.gate import family_lines
        for line in family_lines(v, r.manifest.get("families")):
            print(line)
    code = EXIT_OK if v.passed else EXIT_FAILED
    from vtxo_validate.verdicts.gate import next_steps
    next_steps(args.out)
    return code


def entry():
    """The console script and ``python -m vtxo_validate``: :func:`main`, then
    an immediate exit. Every file is closed (and renamed into place) by then;
    the interpreter's teardown (heyoka's LLVM code, matplotlib) would only add
    0.2 s to every command."""
    import os
    try:
        code = main()
    except BrokenPipeError:  # the reader stopped reading (`| head`, `| grep -q`): nothing left to say
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        os._exit(0)
    except SystemExit as exc:  # argparse: --help, --version, usage errors
        code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else EXIT_USAGE)
        if exc.code is not None and not isinstance(exc.code, int):
            print(exc.code, file=sys.stderr)
    try:
        sys.stdout.flush()
        sys.stderr.flush()
    finally:
        os._exit(code)


def _on_sigterm(signum, frame):
    raise Terminated()


def main(argv=None):
    import signal
    parser = _parser()
    given = sys.argv[1:] if argv is None else [str(a) for a in argv]
    if given and given[0].startswith("-") and given[0] not in ("-h", "--help", "--version"):
        parser.error(f"unrecognized arguments: {given[0]}")   # "did you mean '--version'?"
    args, extra = parser.parse_known_args(given)
    if extra:   # answered with that command's usage, and its nearest flag
        sub = parser.subcommands[args.command]
        if getattr(args, "analysis", None) and isinstance(args.analysis, str):
            kids = [a for a in sub._actions if isinstance(a, argparse._SubParsersAction)]
            sub = kids[0].choices.get(args.analysis, sub) if kids else sub
        sub.error(f"unrecognized arguments: {' '.join(extra)}")
    import shlex
    args.command_line = "vtxo-validate " + shlex.join(sys.argv[1:] if argv is None else [str(a) for a in argv])
    from vtxo_validate.errors import InputError, RegistryError, UserError
    commands = {"cases": _cmd_cases, "models": _cmd_models, "run": _cmd_run, "gate": _cmd_gate, "compare": _cmd_compare,
                "report": _cmd_report, "analyze": _cmd_analyze, "breakdown": _cmd_breakdown,
                "budget": _cmd_budget, "map": _cmd_map}
    old = None
    if args.command in ("run", "map", "breakdown", "budget", "analyze"):   # the commands that compile
        from vtxo_validate.orbital.jit import check_disk_cache
        said = check_disk_cache()
        if said:
            from vtxo_validate.terminal import width, wrap
            for line in wrap(said, width(sys.stderr)):
                print(line, file=sys.stderr)
    try:
        old = signal.signal(signal.SIGTERM, _on_sigterm)
    except ValueError:  # not the main thread (e.g. called from a worker thread): keep the default
        pass
    try:
        return commands[args.command](args)
    except RegistryError as exc:
        from vtxo_validate.terminal import count
        print(f"vtxo-validate: {count(len(exc.problems), 'problem')} in the case files:", file=sys.stderr)
        for p in exc.problems:
            print(f"  {p}", file=sys.stderr)
        return EXIT_USAGE
    except (UserError, InputError) as exc:
        for line in str(exc).splitlines() or [""]:
            print(f"vtxo-validate {args.command}: {line}", file=sys.stderr)
        trace = getattr(exc, "trace", "")  # a model's own traceback (ModelError): its author needs it
        if trace:
            print("  the model's traceback:\n" + "".join(f"    {x}\n" for x in trace.rstrip().splitlines()),
                  file=sys.stderr, end="")
        return EXIT_USAGE
    except OSError as exc:
        if exc.filename is None:
            raise
        # A path the user gave that cannot be read or written: input, not a bug.
        print(f"vtxo-validate {args.command}: {exc.filename}: {exc.strerror or exc}; give a path that "
              "exists and that you can read and write", file=sys.stderr)
        return EXIT_USAGE
    except (KeyboardInterrupt, Terminated) as exc:
        how = "interrupted (Ctrl-C)" if isinstance(exc, KeyboardInterrupt) else "terminated (SIGTERM)"
        # Only `run` keeps work to resume from (its batches); every command
        # writes each file whole or not at all.
        then = ("finished batches are kept, the same command resumes" if args.command == "run" else
                "no file was left half-written, and what it had not finished was not written; run it again")
        print(f"vtxo-validate {args.command}: {how}; {then}", file=sys.stderr)
        return EXIT_SIGINT if isinstance(exc, KeyboardInterrupt) else EXIT_SIGTERM
    except SystemExit as exc:  # no command exits on its own: whatever called exit() is a bug, not a success
        traceback.print_exc()
        print(f"vtxo-validate: internal error: something called exit({exc.code!r}) (exit 3); please report it "
              "with the trace above", file=sys.stderr)
        return EXIT_INTERNAL
    except Exception:  # noqa: BLE001 - the last line of defence: report, exit 3
        traceback.print_exc()
        print("vtxo-validate: internal error (exit 3); please report it with the trace above",
              file=sys.stderr)
        return EXIT_INTERNAL
    finally:
        if old is not None:
            signal.signal(signal.SIGTERM, old)
