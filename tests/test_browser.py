"""The report in a real browser: Playwright (PyPI) driving the system's
headless Chromium (Debian's package; nothing downloads a browser). Without
Chromium or Playwright these tests are skipped with their reason, never
failed."""

import shutil

import pytest

import vtxo_validate as vv
from vtxo_validate.cli import main

from .campaign_cases import PAIR, write_cases

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
pytestmark = [pytest.mark.slow,
              pytest.mark.skipif(not CHROMIUM, reason="headless Chromium not installed (apt-get install chromium)")]
sync_api = pytest.importorskip("playwright.sync_api", reason="Playwright not installed (pip install playwright)")

MULTI = PAIR.replace("[gate]\n", '[model]\nnames = ["calhoun-shah", "hcw"]\n[gate]\n', 1)


@pytest.fixture(scope="module")
def browser():
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=[
            "--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
            "--disable-sync", "--no-first-run"])
        yield b
        b.close()


def _open(browser, path, width=1440):
    page = browser.new_page(viewport={"width": width, "height": 900})
    seen = {"errors": [], "requests": []}
    page.on("console", lambda m: seen["errors"].append(m.text) if m.type == "error" else None)
    page.on("pageerror", lambda exc: seen["errors"].append(str(exc)))
    page.on("request", lambda r: seen["requests"].append(r.url))
    page.goto(path.resolve().as_uri())
    page.wait_for_function("document.body.dataset.ready === '1'")
    page.wait_for_function("typeof Bokeh !== 'undefined' && Bokeh.documents.length > 0")
    return page, seen


@pytest.fixture(scope="module")
def multi_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("browser")
    cases = write_cases(d / "cases", pair=MULTI)
    main(["run", "--cases", str(cases), "--out", str(d / "o"), "--no-progress"])
    assert main(["report", str(d / "o")]) == 0
    return d / "o"


def test_the_multi_model_report_in_chromium(browser, multi_run):
    """The scoreboard's cells are the summary's numbers; filtering to
    failures shows exactly the failing cases; picking a case leaves its
    curves alone on the figure, for every model; no console error; no
    request leaves the file."""
    page, seen = _open(browser, multi_run / "report.html")
    s = vv.open_run(multi_run).summary
    cells = page.eval_on_selector_all("#scoreboard td[data-case]", "els => els.map(e => [e.dataset.case, "
                                      "parseFloat(e.dataset.v)])")
    assert len(cells) == len(s) == 4
    for cid, v in cells:
        assert v == float(s.loc[s.case_id == cid, "max_error_percent"].iloc[0])
    page.check("#fail-only")
    shown = page.eval_on_selector_all("#cases tbody tr", "rs => rs.filter(r => r.style.display !== 'none')"
                                      ".map(r => r.cells[3].textContent)")
    assert sorted(shown) == sorted(s.loc[~s.passed, "case_id"]) and shown
    fam = "pair"
    names = page.evaluate(f"vvRenderers('{fam}').map(r => r.name)")
    assert len(names) == 2 * 4                            # four curves, on the linear and the log figure
    page.select_option(f"#pick-{fam}", "pair-meo@hcw")
    visible = page.evaluate(f"vvRenderers('{fam}').filter(r => r.visible).map(r => r.name.split('|')[2])")
    assert visible == ["pair-meo@hcw", "pair-meo@hcw"]
    page.select_option(f"#pick-{fam}", "")
    assert len(page.evaluate(f"vvRenderers('{fam}').filter(r => r.visible)")) == 8
    page.screenshot(path=str(multi_run / "shot-1440.png"))
    assert not seen["errors"], seen["errors"]
    assert not [u for u in seen["requests"] if not u.startswith(("file:", "data:", "blob:"))], seen["requests"]
    page.close()


def test_the_report_reads_at_390_px_without_sideways_scroll(browser, multi_run):
    page, seen = _open(browser, multi_run / "report.html", width=390)
    assert page.evaluate("document.documentElement.scrollWidth") <= 390
    page.screenshot(path=str(multi_run / "shot-390.png"))
    assert not seen["errors"], seen["errors"]
    page.close()


def test_a_dispersed_familys_page_in_chromium(browser, tmp_path):
    from .test_dispersion import DISP, _file
    d = _file(tmp_path, DISP.replace("samples = 12", "samples = 30"))
    text = (d / "mc.toml").read_text().replace("max_error_percent = 50.0", "max_error_percent = 0.6\npercentile = 90")
    (d / "mc.toml").write_text(text)
    out = tmp_path / "o"
    main(["run", "--cases", str(d), "--out", str(out), "--no-progress", "--summary-only"])
    assert main(["report", str(out)]) == 0
    page, seen = _open(browser, out / "report.html")
    assert page.evaluate("!!vvDoc().get_model_by_name('ecdf|mc-gto') && !!vvDoc().get_model_by_name('tail|mc-gto')")
    f = vv.open_run(out).gate().families[0]
    assert f"{f.cases - f.passing:,} failing cases" in page.inner_text("body")
    assert not seen["errors"], seen["errors"]
    page.close()


def test_the_maps_page_in_chromium(browser, tmp_path):
    """map.html opens with no console error and no request off the file,
    holding a heat map per model and inclination and the best-model map."""
    from vtxo_validate.maps.validity_map import validity_map
    out = tmp_path / "m"
    validity_map(["calhoun-shah", "hcw"], out, ecc=(0.0, 0.5), inc=(0.0,), separation_km=(0.01, 0.1, 1.0),
                 orbits=1.0, thresholds=(1.0,), jobs=1)
    page, seen = _open(browser, out / "map.html")
    names = page.evaluate("vvNames()")
    assert {"map|calhoun-shah|0", "map|hcw|0", "best|0"} <= set(names), names
    assert not seen["errors"], seen["errors"]
    assert not [u for u in seen["requests"] if not u.startswith(("file:", "data:", "blob:"))], seen["requests"]
    page.close()
