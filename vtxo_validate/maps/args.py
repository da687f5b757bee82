"""The ``map`` command's arguments and its run, apart from the numerics
(:mod:`vtxo_validate.maps.validity_map`) so that ``vtxo-validate
--help`` imports nothing heavy."""

from pathlib import Path

from vtxo_validate.argtypes import address, positive_int, positive_number
from vtxo_validate.errors import InputError


def add_parser(sub):
    pv = sub.add_parser("map", help="where each model holds: max error over eccentricity x inclination x separation, "
                        "and the breakdown separations (a campaign)")
    pv.add_argument("--model", action="append", metavar="NAME", dest="models",
                    help="model (default: calhoun-shah); repeatable")
    pv.add_argument("--truth", default="two-body", metavar="TRUTH",
                    help="two-body (default), j2 (the encke truth's J2), or a case file whose [truth] table to use")
    pv.add_argument("--ecc", default="0,0.3,0.6,0.724", metavar="LIST", help="eccentricities (default 0,0.3,0.6,0.724)")
    pv.add_argument("--inc", default="0,28.5", metavar="LIST", help="inclinations, deg (default 0,28.5)")
    pv.add_argument("--separation", default="0.001..10", metavar="A..B|LIST",
                    help="separations, km: A..B (log-spaced, --separation-num points) or a list (default 0.001..10)")
    pv.add_argument("--separation-num", type=positive_int, default=13, metavar="N",
                    help="points of an A..B separation range (default 13)")
    pv.add_argument("--orbits", type=positive_number, default=4.0, metavar="N", help="orbits of each run (default 4)")
    pv.add_argument("--threshold-percent", default="1,2,10", metavar="LIST",
                    help="thresholds of the breakdown separations, %% of the separation (default 1,2,10)")
    pv.add_argument("--perigee-km", type=positive_number, default=6778.0, metavar="R",
                    help="perigee radius of every orbit of the grid, km (default 6778, the paper's GTO)")
    pv.add_argument("--sample-step-s", type=positive_number, default=60.0, metavar="S",
                    help="sample step of each run, s (default 60)")
    pv.add_argument("--out", metavar="DIR", default="map", help="output directory (default: map)")
    pv.add_argument("--jobs", type=positive_int, default=None, metavar="N", help="local worker processes")
    pv.add_argument("--scheduler", metavar="ADDRESS", type=address, help="a Dask scheduler address")
    pv.add_argument("--batch-size", type=positive_int, default=None, metavar="N", help="cases per batch")
    pv.add_argument("--max-steps", type=positive_number, default=1e8, metavar="N",
                    help="refuse a map whose estimated truth integrator steps, grid and bisections together, exceed "
                         "N (default 1e8, as breakdown)")
    return pv


def _floats(flag, s):
    try:
        v = [float(x) for x in s.split(",") if x.strip()]
    except ValueError:
        raise InputError(f"{flag} {s!r}: give comma-separated numbers") from None
    if not v:
        raise InputError(f"{flag} {s!r}: give at least one number")
    return v


def run(args):
    import time

    from vtxo_validate.maps.page import breakdown_text
    from vtxo_validate.maps.validity_map import parse_separations, validity_map
    from vtxo_validate.pipeline.campaign import progress_default
    tic = time.perf_counter()
    rows, brk = validity_map(args.models, args.out, truth=args.truth, ecc=_floats("--ecc", args.ecc),
                             inc=_floats("--inc", args.inc),
                             separation_km=parse_separations(args.separation, args.separation_num),
                             orbits=args.orbits, thresholds=_floats("--threshold-percent", args.threshold_percent),
                             perigee_km=args.perigee_km, sample_step_s=args.sample_step_s, jobs=args.jobs,
                             scheduler=args.scheduler, batch_size=args.batch_size, max_steps=args.max_steps,
                             progress=progress_default())
    print(f"map: {len(rows)} grid points x models in {time.perf_counter() - tic:.1f} s; breakdown separations "
          "(largest separation within the threshold):")
    w = max(len(r["model"]) for r in brk)
    seps = parse_separations(args.separation, args.separation_num)
    from vtxo_validate.maps.scale import distinct_labels
    eccs = sorted({r["ecc"] for r in brk})
    e_text = dict(zip(eccs, distinct_labels(eccs)))        # 0.3 and 0.3000001 told apart
    we = max(len(x) for x in e_text.values())
    for r in brk:
        note = r["note"] if "grid's end" not in r["note"] and "already at" not in r["note"] else ""
        print(f"  e {e_text[r['ecc']]:<{we}} i {r['inc_deg']:<6g} {r['model']:<{w}}  {r['threshold_percent']:>5g} %  "
              f"{breakdown_text(r, seps)}" + (f"  {note}" if note else ""))
    page = (Path(args.out).resolve() / "map.html").as_uri()
    print(f"map: wrote {args.out}/map.csv, {args.out}/breakdown.csv, {args.out}/figures/ and the page {page}; the "
          f"run is {args.out}/run")
    return 0
