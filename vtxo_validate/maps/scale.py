"""The validity map's colours and labels, one scale for the page and the
figures: the heat maps' colour scale anchored on the thresholds (a colour
says which thresholds a cell is within), the best-model map's categories
(which read as neither pass nor fail), and grid labels that tell every value
apart."""

import math

import numpy as np

#: The best-model map's categories: colours that read as neither pass
#: (green) nor fail (red), so that a winning model is never painted as a
#: failure.
MODEL_COLOURS = ["#0072B2", "#CC79A7", "#332288", "#56B4E9", "#7f7f7f", "#9467bd", "#E69F00", "#17becf",
                 "#bcbd22", "#f2a1c2"]


def distinct_labels(values, fmt=lambda v, d: f"{v:.{d}g}"):
    """Labels of ``values`` (all distinct) that tell every one apart: the
    fewest significant digits (3 to 17) at which no two labels agree."""
    for d in range(3, 18):
        out = [fmt(v, d) for v in values]
        if len(set(out)) == len(out):
            return out
    return [repr(float(v)) for v in values]


def scale_range(values, thresholds):
    """(low, high) of the map's one colour scale: the data's span, widened to
    take in a decade below the smallest threshold and the largest one."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v) & (v > 0)]
    lo = min(float(v.min()) if len(v) else math.inf, min(thresholds) / 10.0)
    hi = max(float(v.max()) if len(v) else 0.0, max(thresholds) * 1.01)
    return lo, hi


#: The scale's bands, low to high: within the tightest threshold in greens
#: (darker is lower), one flat colour a band between thresholds (yellow,
#: orange, alternating), above every threshold in reds.
BANDS = (("#00441b", "#74c476"), ("#fed976", "#fed976"), ("#fd8d3c", "#fd8d3c"), ("#cb181d", "#67000d"))


def band_colour(v, low, high, thresholds):
    """The scale's colour of a value ``v`` (%): its band (which thresholds it
    is within), shaded by its place within the band on a log scale."""
    ts = sorted(float(t) for t in thresholds)
    cuts = [low] + [t for t in ts if low < t < high] + [high]
    k = int(np.searchsorted(cuts[1:-1], v, side="left"))     # v on a threshold is within it
    n = len(cuts) - 1
    c0, c1 = BANDS[0] if k == 0 else (BANDS[-1] if k == n - 1 else BANDS[1 + (k - 1) % 2])
    a, z = math.log(cuts[k]), math.log(cuts[k + 1])
    f = min(1.0, max(0.0, (math.log(max(v, 1e-300)) - a) / (z - a))) if z > a else 0.0
    x = [int(c0[i:i + 2], 16) + (int(c1[i:i + 2], 16) - int(c0[i:i + 2], 16)) * f for i in (1, 3, 5)]
    return "#" + "".join(f"{round(c):02x}" for c in x)


def threshold_palette(low, high, thresholds, n=256):
    """The map's colour scale as ``n`` colours evenly spaced in log10 over
    [low, high] (what a log colour mapper and its colour bar take), each the
    band colour of its bin's centre: every threshold falls on a change of
    band, so a colour says which thresholds a cell is within."""
    edges = np.geomspace(low, high, n + 1)
    return [band_colour(float(np.sqrt(edges[j] * edges[j + 1])), low, high, thresholds) for j in range(n)]


def text_colour(hex_colour):
    """Black or white, whichever reads on ``hex_colour`` (its luminance)."""
    r, g, b = (int(hex_colour[i:i + 2], 16) / 255.0 for i in (1, 3, 5))
    return "#111111" if 0.2126 * r + 0.7152 * g + 0.0722 * b > 0.5 else "#ffffff"


def colour_bar_html(low, high, thresholds):
    """The scale's colour bar, in the page's own HTML (one for every map):
    the palette as a gradient on a log axis, a tick and its value at each
    threshold and at the ends."""
    pal = threshold_palette(low, high, thresholds, n=128)
    stops = ", ".join(f"{c} {100 * (j + 0.5) / len(pal):.2f}%" for j, c in enumerate(pal))
    span = math.log10(high) - math.log10(low)

    def at(v):
        return 100.0 * (math.log10(v) - math.log10(low)) / span
    # The thresholds above the bar, its ends below it (held inside the bar's width, so a narrow screen
    # never scrolls sideways).
    marks = "".join(f"<span class='tick' style='left:{at(t):.2f}%'>{t:g} %</span>" for t in sorted(thresholds))
    ends = (f"<span class='end' style='left:0'>{low:.2g} %</span>"
            f"<span class='end' style='right:0'>{high:.3g} %</span>")
    return (f"<div class='scale' id='colour-bar'><div class='scale-ticks'>{marks}</div><div class='scale-bar' "
            f"style='background:linear-gradient(to right, {stops})'></div><div class='scale-ends'>{ends}</div></div>")
