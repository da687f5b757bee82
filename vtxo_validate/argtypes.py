"""argparse types shared by every command (the CLI imports only argparse at
start-up, so these stay free of the numerics)."""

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
