"""The ``analyze`` subcommand's arguments, apart from its numerics so that
``vtxo-validate --help`` imports nothing heavy."""

import argparse
import math

from vtxo_validate.argtypes import positive_int

DEFAULT_FAMILY = "analysis-gto"
#: The family of ``analyze environment``: the same orbit on the satkit truth.
ENV_FAMILY = "analysis-gto-env"
#: Most values of a --windows-h or --focal-m list.
MAX_LIST = 1000
DEFAULT_WINDOWS_H = [0.25, 0.5, 1.0, 1.5, 2.0, 3.0, 4.0]
DEFAULT_FOCAL_M = [100.0, 200.0, 300.0, 400.0, 500.0, 600.0, 700.0, 800.0, 900.0, 1000.0]


def add_parser(sub, parser_class):
    pa = sub.add_parser("analyze", help="formation-keeping Delta-V analyses (paper Figs. 6-11, lifetime)")
    asub = pa.add_subparsers(dest="analysis", required=True, parser_class=parser_class)

    def common(p, focal_list=False, family=DEFAULT_FAMILY):
        p.add_argument("--cases", metavar="DIR", help="case directory (default: the built-in registry)")
        p.add_argument("--family", default=family, help=f"analysis family (default {family})")
        p.add_argument("--orbit", help="orbit of the family (default: its first)")
        p.add_argument("--out", metavar="DIR", default="results/analysis",
                       help="output directory (default: results/analysis)")
        if focal_list:
            p.add_argument("--focal-m", dest="focal_list", type=_float_list, default=DEFAULT_FOCAL_M,
                           metavar="LIST", help="comma-separated focal lengths, m (default 100,200,...,1000)")
        else:
            p.add_argument("--focal-m", type=float, metavar="F", help="focal length |R_ref|, m")
        p.add_argument("--kp", type=float, metavar="K", help="proportional gain, s^-2 (times I)")
        p.add_argument("--kd", type=float, metavar="K", help="derivative gain, s^-1 (times I)")
        return p

    def axis_opt(p, many=True):
        h = ("named axis or RA,DEC in degrees (ECI, towards the source)"
             + ("; repeatable (default: the seven named axes)" if many else " (default: normal)"))
        p.add_argument("--axis", action="append" if many else "store", metavar="AXIS", help=h)
        return p

    axis_opt(common(asub.add_parser("accel", help="|u(t)| over four orbits and near apogee for the named axes")))
    p = common(asub.add_parser("pointing", help="Delta-V sky map over a window centred at apogee"))
    p.add_argument("--window-h", type=float, metavar="H")
    p.add_argument("--step-deg", type=float, default=5.0, metavar="S", help="sky grid step (default 5)")
    p.add_argument("--max-directions", type=positive_int, default=100_000, metavar="N",
                   help="refuse a sky grid of more directions (default 100,000, about 30 s)")
    p = axis_opt(common(asub.add_parser("window", help="Delta-V per hour against window length")))
    p.add_argument("--windows-h", type=_float_list, default=DEFAULT_WINDOWS_H, metavar="LIST",
                   help="comma-separated window lengths, h")
    p = common(asub.add_parser("focal", help="Delta-V per hour against focal length (orbit normal)"),
               focal_list=True)
    p.add_argument("--window-h", type=float, metavar="H")
    p.add_argument("--no-truth", action="store_true", help="skip the truth closed-loop column")
    p = axis_opt(common(asub.add_parser("lifetime", help="observation hours a Delta-V budget buys")), many=False)
    p.add_argument("--budget-m-s", type=float, default=100.0, metavar="B", help="Delta-V budget, m/s")
    p.add_argument("--window-h", type=float, metavar="H")
    p = axis_opt(common(asub.add_parser(
        "environment", help="Delta-V per hour with the PD loop closed on the real-environment truth, each force "
        "in turn, against no environment"), family=ENV_FAMILY), many=False)
    p.add_argument("--window-h", type=float, metavar="H")
    p.add_argument("--epoch", metavar="UTC", help="ISO 8601 UTC epoch of t = 0 (default: the family's epoch_utc)")
    p.add_argument("--control-step-s", type=float, default=1.0, metavar="S",
                   help="the PD law's sample-and-hold period on the satkit truth (default 1 s)")
    return pa


def _float_list(s):
    try:
        v = [float(x) for x in s.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {s!r}") from None
    if not v or any(not math.isfinite(x) or x <= 0 for x in v):
        raise argparse.ArgumentTypeError(f"expected positive numbers, got {s!r}")
    if len(v) > MAX_LIST:
        raise argparse.ArgumentTypeError(f"{len(v):,} values, more than the {MAX_LIST:,} a list may hold "
                                         "(each is a run of its own)")
    return v
