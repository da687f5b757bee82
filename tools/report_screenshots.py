"""The report's screenshots in docs/img/: the page of a two-model run of
the paper's GTO under J2 (the paper's model within its regression ceiling,
koenig-j2 beside it), of the default registry run, and of a dispersed
family, each at 1,440 and 390 px, in the system's headless Chromium through
Playwright.

Usage: python3 tools/report_screenshots.py [--work DIR]
"""

import argparse
import shutil
import tempfile
from pathlib import Path

from vtxo_validate.cli import main as cli

DOCS = Path(__file__).resolve().parent.parent / "docs" / "img"
MC = """family = "mc-gto"
description = "the paper's GTO with insertion errors, gated at the 90th percentile"
[formation]
separation_km = [0.1, 0.0, 0.0]
[run]
orbits = 4
sample_step_s = 300.0
[gate]
max_error_percent = 1.2
percentile = 90
confidence = 0.9
[dispersion]
samples = 400
seed = 1
[dispersion.keys]
"orbit.inc_deg" = { truncnorm = [0.0, 0.5, 0.0, 5.0] }
"orbit.ta_deg" = { normal = [0.0, 2.0] }
"formation.separation_km" = { uniform = [[0.08, -0.01, -0.01], [0.12, 0.01, 0.01]] }
[[orbit]]
name = "gto"
perigee_radius_km = 6778.0
apogee_radius_km = 42164.0
inc_deg = 0.0
raan_deg = 0.0
aop_deg = 0.0
ta_deg = 0.0
"""


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", default=None)
    a = ap.parse_args()
    work = Path(a.work or tempfile.mkdtemp(prefix="report-shots-"))
    runs = {"two-models": ["run", "env-gto-2-j2-gto-separation_km0", "env-gto-2-j2-gto-separation_km1",
                           "--model", "calhoun-shah", "--model", "koenig-j2", "--model", "gim-alfriend"],
            "registry": ["run"]}
    for name, argv in runs.items():
        cli(argv + ["--out", str(work / name), "--no-progress"])
    (work / "mc").mkdir(exist_ok=True)
    (work / "mc" / "mc.toml").write_text(MC)
    cli(["run", "--cases", str(work / "mc"), "--out", str(work / "dispersed"), "--no-progress", "--summary-only"])
    from playwright.sync_api import sync_playwright
    DOCS.mkdir(parents=True, exist_ok=True)
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=shutil.which("chromium"), args=["--no-sandbox", "--disable-gpu",
                                                                             "--disable-background-networking"])
        for name in ("two-models", "registry", "dispersed"):
            cli(["report", str(work / name)])
            for width, height in ((1440, 1100), (390, 1500)):
                page = b.new_page(viewport={"width": width, "height": height})
                page.goto((work / name / "report.html").resolve().as_uri())
                page.wait_for_function("document.body.dataset.ready === '1'")
                page.wait_for_timeout(800)
                out = DOCS / f"report-{name}-{width}.png"
                page.screenshot(path=str(out))
                print(f"{out} ({out.stat().st_size:,} bytes; page {page.evaluate('document.body.scrollHeight'):,} "
                      f"px tall; report {(work / name / 'report.html').stat().st_size:,} bytes)")
                page.close()
        b.close()


if __name__ == "__main__":
    main()
