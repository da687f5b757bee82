"""Small real case files for the campaign, gate, compare, report and plugin tests.

Eccentric, inclined orbits with every angle nonzero and skew separations;
one or two orbits at coarse samples so that a whole campaign runs in about a
second. Nothing here is mocked: every test runs truth and the linear model.
"""

SWEEP = """\
family = "sweep"
description = "inclination and separation grid on an eccentric orbit"
[formation]
separation_km = [0.1, 0.0, 0.0]
[run]
orbits = 1
sample_step_s = 300.0
[gate]
max_error_percent = 12.0
final_error_percent = 11.0
baseline_tolerance_percent = 1e-6
[[gate.at]]
orbits = 0.5
max_error_percent = 5.0
[sweep]
"orbit.inc_deg" = {start = 10, stop = 70, step = 30}
"formation.separation_km" = [[0.1, 0.2, -0.3], [0.9, -0.4, 0.25]]
[[orbit]]
name = "heo"
perigee_radius_km = 7000.0
apogee_radius_km = 40000.0
inc_deg = 0.0
raan_deg = 35.0
aop_deg = 120.0
ta_deg = 15.0
"""

PAIR = """\
family = "pair"
description = "two orbits, one that passes its gate and one that fails it"
[formation]
separation_km = [0.3, -0.2, 0.4]
[run]
orbits = 2
sample_step_s = 300.0
[gate]
max_error_percent = 5.0
baseline_tolerance_percent = 1e-6
[[orbit]]
name = "meo"
sma_km = 26560.0
ecc = 0.05
inc_deg = 55.0
raan_deg = 10.0
aop_deg = 40.0
ta_deg = 300.0
[[orbit]]
name = "gto-tight"
perigee_radius_km = 6778.0
apogee_radius_km = 42164.0
inc_deg = 27.0
raan_deg = 80.0
aop_deg = 200.0
ta_deg = 5.0
max_error_percent = 0.01
"""


def write_cases(d, **files):
    d.mkdir(parents=True, exist_ok=True)
    for name, text in files.items():
        (d / f"{name}.toml").write_text(text)
    return d


def untimed(path):
    """summary.csv's text without its compute_s column (a measured time, the
    one column two runs of the same cases never share)."""
    import csv
    import io
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    k = rows[0].index("compute_s") if "compute_s" in rows[0] else None
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerows([r[:k] + r[k + 1:] if k is not None else r for r in rows])
    return buf.getvalue()


def without_time(df):
    """A summary DataFrame without its compute_s column."""
    return df.drop(columns=["compute_s"], errors="ignore")
