"""What the terminal shows: colour where a person reads it, plain text in a
pipe, in CI logs and under ``NO_COLOR`` (https://no-color.org), and the
width a table may take.

A verdict word is coloured by what it says: ``FAIL`` and ``REGRESSED`` red,
``ceiling`` (within a regression ceiling, which claims no validity) yellow,
``pass`` green. Nothing else is coloured.
"""

import os
import shutil
import sys

_CODES = {"red": "31;1", "yellow": "33", "green": "32", "bold": "1", "dim": "2"}
_WORD_COLOUR = {"FAILED": "red", "PASSED": "green", "NO CLAIM": "yellow",
                "FAIL": "red", "REGRESSED": "red", "fail": "red", "over ceiling": "red", "ceiling": "yellow",
                "INCONSISTENT": "red", "consistent": "green",
                "pass": "green"}


def count(n, singular, plural=None):
    """"1 problem", "2 problems", "1,000 cases": a count that agrees with
    its noun (``plural`` where adding an s is wrong: "families")."""
    return f"{n:,} {singular if n == 1 else (plural or singular + 's')}"


def num(v):
    """A parameter as given: the shortest text that reads back as the same
    float (1.0000001, never "1"; 2.0 as "2")."""
    v = float(v)
    return str(int(v)) if v.is_integer() and abs(v) < 1e15 else repr(v)


def pct(v):
    """A fraction as a percentage, every digit it was given kept:
    0.9999999999 -> "99.99999999" (never "100"), 0.95 -> "95"."""
    from decimal import Decimal
    d = (Decimal(repr(float(v))) * 100).normalize()
    text = format(d, "f")
    return text.rstrip("0").rstrip(".") if "." in text else text


def colour_enabled(stream=None):
    """Whether to colour ``stream`` (default stdout): a terminal, without
    NO_COLOR (any value) and not TERM=dumb; FORCE_COLOR forces it."""
    stream = stream or sys.stdout
    if os.environ.get("FORCE_COLOR"):
        return True
    if "NO_COLOR" in os.environ or os.environ.get("TERM") == "dumb":
        return False
    isatty = getattr(stream, "isatty", None)
    return bool(isatty and isatty())


def paint(text, colour, enabled):
    return f"\x1b[{_CODES[colour]}m{text}\x1b[0m" if enabled and colour else text


def word(text, enabled, width=0):
    """A verdict word, padded to ``width`` before it is coloured (so columns
    line up whether or not it is)."""
    return paint(f"{text:<{width}}", _WORD_COLOUR.get(text), enabled)


def width(stream=None):
    """Columns a table may take: the terminal's, 80 in a pipe."""
    stream = stream or sys.stdout
    isatty = getattr(stream, "isatty", None)
    if isatty and isatty():
        return shutil.get_terminal_size((80, 24)).columns
    return 80


def wrap(text, n, first="", rest=None):
    """``text`` broken at spaces into lines of at most ``n`` characters,
    the first after the prefix ``first`` (colour codes in it take no
    room), the next after ``rest`` (as many blanks by default). A word is
    never broken, so a number never is; a word longer than a line (a path)
    stands on its own line."""
    import re
    import textwrap
    shown = len(re.sub(r"\x1b\[[0-9;]*m", "", first))
    rest = " " * shown if rest is None else rest
    # A unit and a comparison stay with their number: "90 %", ">= 90 %".
    glued = re.sub(r"(?<=\S) (?=%|km\b|m\b|s\b|x\b|orbits?\b)|(?<=[<>=]) (?=\d)", "\0", text)
    lines = textwrap.wrap(glued, max(20, n - shown), break_long_words=False, break_on_hyphens=False) or [""]
    lines = [x.replace("\0", " ") for x in lines]
    return [first + lines[0]] + [rest + x for x in lines[1:]]


def clip(text, n):
    """``text`` in at most n characters, the middle elided (case ids differ
    at their ends: family at the start, sweep point and model at the end)."""
    if len(text) <= n or n < 5:
        return text
    keep = n - 1
    return text[:keep // 2] + "…" + text[len(text) - (keep - keep // 2):]


def suggestion(parser, message):
    """"; did you mean 'run'?" for a mistyped command or flag: the
    nearest of this parser's commands or options (difflib)."""
    import argparse
    import difflib
    import re
    m = re.search(r"invalid choice: '([^']*)'", message)
    if m:
        choices = [c for a in parser._actions if isinstance(a, argparse._SubParsersAction) for c in a.choices]
        choices += [c for a in parser._actions if a.choices and not isinstance(a, argparse._SubParsersAction)
                    for c in a.choices]
        near = difflib.get_close_matches(m.group(1), [str(c) for c in choices], n=1)
        return f"; did you mean {near[0]!r}?" if near else ""
    m = re.search(r"unrecognized arguments: (.*)", message)
    if m:
        flags, todo = [], [parser]
        while todo:  # the root reports a subcommand's unknown flag: look through every parser
            p = todo.pop()
            flags += [o for a in p._actions for o in a.option_strings]
            todo += [c for a in p._actions if isinstance(a, argparse._SubParsersAction) for c in a.choices.values()]
        flags = sorted(set(flags))
        hints = []
        for arg in m.group(1).split():
            if arg.startswith("-"):
                near = difflib.get_close_matches(arg.split("=")[0], flags, n=1)
                if near:
                    hints.append(f"{near[0]} (for {arg})")
        return f"; did you mean {', '.join(hints)}?" if hints else ""
    return ""
