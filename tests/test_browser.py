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
    # Any console message at all (issue 31: "no console warning on any page"; BokehJS's start-up
    # chatter included), not only errors.
    page.on("console", lambda m: seen["errors"].append(f"{m.type}: {m.text}"))
    page.on("pageerror", lambda exc: seen["errors"].append(str(exc)))
    page.on("request", lambda r: seen["requests"].append(r.url))
    page.goto(path.resolve().as_uri())
    page.wait_for_function("document.body.dataset.ready === '1'")
    page.wait_for_function("typeof Bokeh !== 'undefined' && Bokeh.documents.length > 0")
    return page, seen


def _legend_click(page, figure, label):
    """Click the legend entry ``label`` of the figure named ``figure`` as a
    user does: the mouse at the entry's centre on the screen (BokehJS draws
    its legend as elements in the figure's shadow DOM)."""
    box = page.evaluate("""([fig, label]) => {
        const v = [...Bokeh.index.all_views()].find(v => v.model.type === 'Legend' && v.parent
                                                     && v.parent.model.name === fig);
        const e = v.entries.find(e => e.el.textContent === label);
        e.el.scrollIntoView({block: 'center'});
        const r = e.el.getBoundingClientRect();
        return [r.x + r.width / 2, r.y + r.height / 2]; }""", [figure, label])
    page.mouse.click(*box)
    page.wait_for_timeout(100)


def _drawn(page, figure):
    """The (case, model) of each curve the figure draws: shown and not muted."""
    return sorted(page.evaluate(f"""vvDoc().get_model_by_name('{figure}').renderers
        .filter(r => r.name && r.name.startsWith('curve|') && r.visible && !r.muted)
        .map(r => r.name.split('|').slice(2, 4).join(' '))"""))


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
    # Toggling a model by its legend entry hides its curves, and only its:
    # through a case pick and a switch to the log scale, until clicked again.
    both = ["pair-gto-tight calhoun-shah", "pair-gto-tight@hcw hcw", "pair-meo calhoun-shah", "pair-meo@hcw hcw"]
    assert _drawn(page, f"fig|{fam}|lin") == both
    _legend_click(page, f"fig|{fam}|lin", "hcw")
    assert _drawn(page, f"fig|{fam}|lin") == ["pair-gto-tight calhoun-shah", "pair-meo calhoun-shah"]
    page.select_option(f"#pick-{fam}", "pair-meo")
    assert _drawn(page, f"fig|{fam}|lin") == ["pair-meo calhoun-shah"]
    page.select_option(f"#pick-{fam}", "pair-meo@hcw")
    assert _drawn(page, f"fig|{fam}|lin") == []             # the picked case's model is hidden
    page.select_option(f"#pick-{fam}", "")
    page.select_option(f"#scale-{fam}", "log")
    assert _drawn(page, f"fig|{fam}|log") == ["pair-gto-tight calhoun-shah", "pair-meo calhoun-shah"]
    page.select_option(f"#scale-{fam}", "lin")
    _legend_click(page, f"fig|{fam}|lin", "hcw")
    assert _drawn(page, f"fig|{fam}|lin") == both
    # Each distinct threshold of the family is drawn, named in the legend.
    assert sorted(page.evaluate(f"""vvDoc().get_model_by_name('fig|{fam}|lin').renderers
        .filter(r => r.name && r.name.startsWith('threshold|')).map(r => parseFloat(r.name.split('|')[3]))""")) \
        == sorted(set(s["threshold_percent"]))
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


def test_every_failing_draw_is_found_by_id_past_the_listed_ones(browser, tmp_path, monkeypatch):
    """Past the MAX_LISTED failing cases the page lists, each failing case
    is still found by its id in the page, with its error and the command
    that reruns it alone; a passing case is not among them."""
    from vtxo_validate.verdicts import page as page_mod

    from .test_dispersion import DISP, _file
    monkeypatch.setattr(page_mod, "MAX_LISTED", 3)
    d = _file(tmp_path, DISP.replace("samples = 12", "samples = 40"))
    text = (d / "mc.toml").read_text().replace("max_error_percent = 50.0", "max_error_percent = 0.6\npercentile = 90")
    (d / "mc.toml").write_text(text)
    out = tmp_path / "o"
    main(["run", "--cases", str(d), "--out", str(out), "--no-progress", "--summary-only"])
    assert main(["report", str(out)]) == 0
    run = vv.open_run(out)
    ids, errs, ok, _ = run.family_cases("mc-gto")
    failing = [i for i, good in zip(ids, ok) if not good]
    assert len(failing) > 3, "the case needs more failing draws than the page lists"
    page, seen = _open(browser, out / "report.html")
    listed = page.eval_on_selector_all("#f-mc-gto ~ div table tbody tr td:first-child code",
                                       "els => els.map(e => e.textContent)")
    for cid in failing:
        page.fill("#find-mc-gto", cid)
        found = page.eval_on_selector_all("#found-mc-gto tr", "rs => rs.map(r => [...r.cells].map(c => c.textContent))")
        row = [r for r in found if r[0] == cid]
        assert row, (cid, found)
        assert float(row[0][1]) == pytest.approx(float(errs[list(ids).index(cid)]), rel=1e-3)
        assert row[0][2].startswith(f"vtxo-validate run {cid} --cases ")
    passing = next(i for i, good in zip(ids, ok) if good)
    page.fill("#find-mc-gto", passing)
    assert page.inner_text("#nfound-mc-gto").startswith("0 of ")
    assert set(failing) - set(listed), "some failing case must be findable only by the search"
    assert not seen["errors"], seen["errors"]
    page.close()


def test_the_comparison_page_in_chromium(browser, tmp_path):
    """compare.html: the most-moved case first in its table, each drawn case
    with both runs' curves and their difference; no console error, no
    request off the file."""
    a_cases = write_cases(tmp_path / "ca", pair=PAIR)
    b_cases = write_cases(tmp_path / "cb", pair=PAIR.replace("[0.3, -0.2, 0.4]", "[0.6, -0.4, 0.8]"))
    for c, o in ((a_cases, "a"), (b_cases, "b")):
        main(["run", "--cases", str(c), "--out", str(tmp_path / o), "--no-progress"])
    assert main(["compare", str(tmp_path / "a"), str(tmp_path / "b"), "--out", str(tmp_path / "cmp")]) == 0
    import csv
    with (tmp_path / "cmp" / "compare.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    moved = max(rows, key=lambda r: abs(float(r["max_error_diff"])))["case_id"]
    page, seen = _open(browser, tmp_path / "cmp" / "compare.html")
    assert page.inner_text("#moved tbody tr:first-child td:first-child") == moved
    names = page.evaluate("(() => { const n = []; vvDoc()._all_models.forEach(m => m.name && n.push(m.name)); "
                          "return n; })()")
    for r in rows:
        assert {f"a|{r['case_id']}", f"b|{r['case_id']}", f"diff|{r['case_id']}"} <= set(names), names
    assert not seen["errors"], seen["errors"]
    assert not [u for u in seen["requests"] if not u.startswith(("file:", "data:", "blob:"))], seen["requests"]
    assert page.evaluate("document.documentElement.scrollWidth") <= 1440
    page.close()


def test_the_maps_page_in_chromium(browser, tmp_path):
    """map.html opens with no console message and no request off the file
    (two eccentricities 1e-7 apart once threw "duplicate factor"),
    holding a heat map per model and inclination and the best-model map."""
    from vtxo_validate.maps.validity_map import validity_map
    out = tmp_path / "m"
    validity_map(["calhoun-shah", "hcw"], out, ecc=(0.0, 0.5, 0.5000001), inc=(0.0,), separation_km=(0.01, 0.1, 1.0),
                 orbits=1.0, thresholds=(1.0,), jobs=1)
    page, seen = _open(browser, out / "map.html")
    names = page.evaluate("vvNames()")
    assert {"map|calhoun-shah|0", "map|hcw|0", "best|0"} <= set(names), names
    assert not seen["errors"], seen["errors"]
    assert not [u for u in seen["requests"] if not u.startswith(("file:", "data:", "blob:"))], seen["requests"]
    page.close()


J2_PAIR = PAIR.replace("[gate]\n", '[model]\nnames = ["calhoun-shah", "koenig-j2"]\n[truth]\nperturbations = ["j2"]\n'
                       '[gate.model.koenig-j2]\nkind = "requirement"\nmax_error_percent = 2.0\n[gate]\n'
                       'kind = "regression"\n', 1).replace("max_error_percent = 5.0", "max_error_percent = 90.0") \
    .replace("max_error_percent = 0.01", "max_error_percent = 95.0")


@pytest.mark.parametrize("width", [1440, 390])
def test_the_charts_show_the_data_and_name_every_curve_and_threshold(browser, tmp_path, width):
    """Issue 31, item 5: the hover gives each sample's own values (case,
    model, error, margin to its threshold), never the pointer's position or
    a renderer's name; the requirement and the regression ceiling are drawn
    and labelled apart; each orbit is named in the legend; the log scale
    starts at the data; no console message at all."""
    d = write_cases(tmp_path / "cases", pair=J2_PAIR)
    main(["run", "--cases", str(d), "--out", str(tmp_path / "o"), "--no-progress"])
    assert main(["report", str(tmp_path / "o")]) == 0
    page, seen = _open(browser, tmp_path / "o" / "report.html", width)
    for scale in ("lin", "log"):
        fig = f"fig|pair|{scale}"
        tips = page.evaluate(f"""vvDoc().get_model_by_name('{fig}').toolbar.tools
            .filter(t => t.type === 'HoverTool').map(t => t.tooltips.map(x => x[1]).join(' '))""")
        assert len(tips) == 1 and not any(k in tips[0] for k in ("$x", "$y", "$name")), tips
        assert all(k in tips[0] for k in ("@case", "@model", "@total", "@margin", "@limit")), tips
        # The hover's fields are the samples' own: the margin is the threshold less the error.
        rows = page.evaluate(f"""vvDoc().get_model_by_name('{fig}').renderers
            .filter(r => r.name && r.name.startsWith('curve|')).map(r => {{const d = r.data_source.data;
              return [r.name, d.case[1], d.model[1], d.total[1], d.margin[1], d.limit[1]]}})""")
        assert len(rows) == 4
        for name, case, model, total, margin, limit in rows:
            assert name.split("|")[3] == model and case.startswith("pair: ")
            want = 2.0 if model == "koenig-j2" else (90.0 if "meo" in name else 95.0)
            assert abs(margin - (want - total)) < 1e-4 * want
            assert limit == (f"{want:g} % requirement" if model == "koenig-j2" else f"{want:g} % regression ceiling")
        labels = page.evaluate(f"""[...Bokeh.index.all_views()].filter(v => v.model.type === 'Legend'
            && v.parent && v.parent.model.name === '{fig}').flatMap(v => v.model.items.map(i => i.label.value))""")
        assert {"calhoun-shah", "koenig-j2", "meo", "gto-tight", "requirement 2 %",
                "regression ceiling 90 % (no claim)", "regression ceiling 95 % (no claim)"} <= set(labels), labels
        dashes = page.evaluate(f"""Object.fromEntries(vvDoc().get_model_by_name('{fig}').renderers
            .filter(r => r.name && r.name.startsWith('threshold|'))
            .map(r => [r.name.split('|')[2], JSON.stringify(r.glyph.line_dash)]))""")
        assert set(dashes) == {"requirement", "regression"} and dashes["requirement"] != dashes["regression"]
    start = page.evaluate("vvDoc().get_model_by_name('fig|pair|log').y_range.start")
    assert 1e-9 < start < 0.01, start       # t = 0's round-off (1e-14 % or 0) stretched it over twelve decades
    assert not seen["errors"], seen["errors"]
    page.close()


@pytest.fixture(scope="module")
def every_page(tmp_path_factory):
    """One of each page: a report holding plain cases of two models, a
    statistical family and a covariance group; compare's page over runs of
    different lengths; the baseline page; the map."""
    from .test_covariance import _bounded
    from .test_dispersion import DISP, _file
    d = tmp_path_factory.mktemp("pages")
    cases = _file(d / "mc", DISP, extra="percentile = 50")
    write_cases(cases, pair=MULTI, cov=_bounded(samples=40).replace('family = "cov"', 'family = "cov"', 1))
    main(["run", "--cases", str(cases), "--out", str(d / "o"), "--no-progress", "--every-draw"])
    assert main(["report", str(d / "o")]) == 0
    short = write_cases(d / "short", pair=MULTI.replace("orbits = 2", "orbits = 1"))
    main(["run", "--cases", str(short), "--out", str(d / "s"), "--no-progress"])
    main(["compare", str(d / "o"), str(d / "s"), "--out", str(d / "cmp")])
    main(["compare", "--baseline", str(d / "s"), "--baseline-dir", str(d / "bl"), "--update-baseline"])
    moved = write_cases(d / "moved", pair=MULTI.replace("orbits = 2", "orbits = 1").replace("[0.3, -0.2, 0.4]",
                                                                                        "[0.31, -0.2, 0.4]"))
    main(["run", "--cases", str(moved), "--out", str(d / "mv"), "--no-progress"])
    main(["compare", "--baseline", str(d / "mv"), "--baseline-dir", str(d / "bl"), "--out", str(d / "blp")])
    from vtxo_validate.maps.validity_map import validity_map
    validity_map(["calhoun-shah", "hcw"], d / "m", ecc=(0.0, 0.5), inc=(0.0,), separation_km=(0.01, 0.1, 1.0),
                 orbits=1.0, thresholds=(1.0, 2.0, 10.0), jobs=1)
    return {"report": d / "o" / "report.html", "compare": d / "cmp" / "compare.html",
            "baseline": d / "blp" / "baseline.html", "map": d / "m" / "map.html"}


@pytest.mark.parametrize("width", [1440, 390])
@pytest.mark.parametrize("name", ["report", "compare", "baseline", "map"])
def test_every_page_at_1440_and_390_px_has_no_console_message(browser, every_page, name, width):
    """Issue 31: every page checked in Chromium at 1,440 and 390 px, with no
    console message of any kind and no sideways scroll."""
    path = every_page[name]
    assert path.is_file(), path
    page = browser.new_page(viewport={"width": width, "height": 900})
    said = []
    page.on("console", lambda m: said.append(f"{m.type}: {m.text}"))
    page.on("pageerror", lambda exc: said.append(str(exc)))
    page.goto(path.resolve().as_uri())
    page.wait_for_function("typeof Bokeh !== 'undefined' && Bokeh.documents.length > 0")
    page.wait_for_timeout(500)
    assert not said, said
    assert page.evaluate("document.documentElement.scrollWidth") <= width
    page.screenshot(path=str(path.with_name(f"shot-{name}-{width}.png")), full_page=True)
    page.close()
