"""argparse types shared by every command, and each command's --help text
(the CLI imports only argparse at start-up, so these stay free of the
numerics)."""

import argparse


def positive_number(s):
    """A finite number > 0."""
    try:
        v = float(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {s!r}") from None
    if not v > 0 or v == float("inf"):
        raise argparse.ArgumentTypeError(f"must be a positive number, got {s}")
    return v


def address(s):
    """A non-empty scheduler address (``--scheduler ''`` ran on the local
    machine as if none were given)."""
    if not s.strip():
        raise argparse.ArgumentTypeError("is empty; give a Dask scheduler address, e.g. tcp://host:8786, or drop "
                                         "--scheduler to run on this machine")
    return s


def positive_int(s):
    """A whole number >= 1 (a count or a limit)."""
    try:
        v = int(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {s!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be a positive whole number: it must be >= 1, got {v}")
    return v


_CODES = "  0  {ok}\n  1  {fail}\n  2  a usage or input error (the reason on stderr)\n  3  an internal error"
#: Each command's --help text (the CLI sets it on its parsers): (description,
#: exit codes, example).
HELP = {
    "cases": ("List the case registry (the built-in one, or --cases DIR): one row per case, a dispersed family at "
              "its medians; every problem of every file is listed, with the file, the key and the fix.",
              _CODES.format(ok="the registry is valid", fail="(not used)"), "vtxo-validate cases --cases my_cases"),
    "models": ("List the models under test this installation can find: the built-in zoo and any package's "
               "vtxo_validate.models entry points, with their options and sources.",
               _CODES.format(ok="listed", fail="(not used)"), "vtxo-validate models"),
    "run": ("Run cases through the nonlinear truth and each model under test, compare them, and write the run "
            "directory (summary, checks, time series, figures, a manifest with every file's digest).",
            _CODES.format(ok="every threshold holds (PASSED, or NO CLAIM when every pass is a regression ceiling)",
                          fail="a threshold, a statistical family or a covariance group fails (FAILED)"),
            "vtxo-validate run drift-100m-gto --model calhoun-shah --model koenig-j2 --out results/two"),
    "gate": ("Recompute every verdict of a finished run from its files (each checked against the manifest's "
             "digest), print it, and write JUnit XML and a step summary for CI.",
             _CODES.format(ok="every threshold holds", fail="a threshold fails"),
             "vtxo-validate gate results/latest --junit junit.xml --summary-md summary.md"),
    "compare": ("Compare two runs case by case (cases defined differently named first), or a run's error curves "
                "against the committed baselines (--baseline).",
                _CODES.format(ok="compared; with --baseline, every curve within its tolerance",
                              fail="with --baseline, a curve regressed or has no baseline"),
                "vtxo-validate compare results/main results/changed --out compare"),
    "report": ("Write a finished run's self-contained HTML page (report.html) and print its file:// address.",
               _CODES.format(ok="written, whatever the verdict", fail="(not used)"),
               "vtxo-validate report results/latest"),
    "budget": ("Split each case's model error into linearization, reference orbit and differential forces, with "
               "perturbed truths.", _CODES.format(ok="written", fail="(not used)"),
               "vtxo-validate budget results/latest --out budget"),
    "breakdown": ("The largest separation at which each model stays within a threshold, per case and direction, "
                  "bisected.", _CODES.format(ok="written", fail="(not used)"),
                  "vtxo-validate breakdown drift-100m-gto --threshold-percent 2 --model koenig-j2"),
    "map": ("Where each model holds: the max error over eccentricity x inclination x separation, the breakdown "
            "separations, and the map's page.", _CODES.format(ok="written", fail="(not used)"),
            "vtxo-validate map --model calhoun-shah --model koenig-j2 --truth j2 --out map"),
    "analyze": ("The paper's formation-keeping Delta-V analyses: acceleration, pointing, window, focal length, "
                "lifetime and the real environment.", _CODES.format(ok="written", fail="(not used)"),
                "vtxo-validate analyze window --out analysis"),
}
