"""Rerun commands that mean what they say (issue 31, item 7): the report's
command for a draw judges that draw by its own threshold, says it is one
draw of its family, runs only the model named, into its own --out; and
`run --last-failed RUN` reruns exactly RUN's failing cases into a new
directory."""

import re
import shlex

import vtxo_validate as vv
from vtxo_validate.cli import main

from .campaign_cases import PAIR, write_cases
from .test_dispersion import DISP, _file


def _family(tmp_path):
    """20 draws of a two-model family at its 90th percentile with 90 %
    confidence: 0.6 % passes about half the paper's model's draws."""
    d = _file(tmp_path, DISP.replace("samples = 12", "samples = 20"), extra='')
    text = (d / "mc.toml").read_text().replace(
        "max_error_percent = 50.0", "max_error_percent = 0.6\npercentile = 90\nconfidence = 0.9").replace(
        "[gate]", '[model]\nnames = ["calhoun-shah", "hcw"]\n[gate.model.hcw]\nmax_error_percent = 1000.0\n[gate]', 1)
    (d / "mc.toml").write_text(text)
    out = tmp_path / "o"
    assert main(["run", "--cases", str(d), "--out", str(out), "--no-figures", "--no-progress"]) == 1
    return d, out


def test_the_reports_rerun_command_judges_one_draw_alone_with_its_model_into_its_own_out(tmp_path, capsys,
                                                                                          monkeypatch):
    d, out = _family(tmp_path)
    assert main(["report", str(out)]) == 0
    page = (out / "report.html").read_text()
    cmds = re.findall(r"<code>(vtxo-validate run [^<]*)</code>", page)
    assert cmds, "the page lists no rerun command"
    assert "one draw of mc-gto@calhoun-shah, judged by its own thresholds" in page
    # hcw's family fails its gate with every draw passing (20 of 20: the lower bound 89.1 % < 90 %), so its
    # worst list holds draws that pass their own threshold: take one.
    s = vv.open_run(out).summary
    passing = set(s.loc[s.passed & s.case_id.str.contains("@hcw"), "case_id"])
    cmd = next(c for c in cmds if shlex.split(c.replace("&#x27;", "'"))[2] in passing)
    argv = shlex.split(cmd.replace("&#x27;", "'"))
    assert argv[:2] == ["vtxo-validate", "run"] and "--out" in argv and "--model" in argv
    assert argv[argv.index("--model") + 1] == "hcw"
    monkeypatch.chdir(tmp_path)
    before = (out / "manifest.json").read_text()
    capsys.readouterr()
    # Before: this draw, judged at its family's 90th percentile with 90 % confidence alone, failed (lower
    # bound 10 % < 90 %), both models ran, and it wrote over results/latest.
    assert main(argv[1:] + ["--no-progress"]) == 0
    said = " ".join(capsys.readouterr().out.split())
    assert "1 draw of the dispersed family mc-gto (gated at its 90th percentile with 90 % confidence) picked by " \
           "id: it is judged alone by its own thresholds" in said, said
    rerun = tmp_path / argv[argv.index("--out") + 1]
    r = vv.open_run(rerun)
    assert r.case_ids == [argv[2]] and r.gate().passed and not r.gate().families
    assert (out / "manifest.json").read_text() == before and not (tmp_path / "results" / "latest").exists()


def test_last_failed_reruns_exactly_the_failing_cases_into_a_new_directory(tmp_path, capsys):
    d, out = _family(tmp_path)
    plain = write_cases(tmp_path / "plain", pair=PAIR)
    assert main(["run", "--cases", str(plain), "--out", str(tmp_path / "p"), "--no-progress", "--no-figures"]) == 1
    for run, want in ((tmp_path / "p", ["pair-gto-tight"]), (out, None)):
        if want is None:   # the failing draws of the failing family, each model's
            s = vv.open_run(run).summary
            thr = {i: vv.open_run(run).manifest["thresholds"][i]["max_error_percent"] for i in s.case_id}
            want = [i for i, e in zip(s.case_id, s.max_error_percent) if not e <= thr[i]]
            assert want and all("@" not in i for i in want)     # hcw holds its 1000 %: only the paper's model fails
        before = (run / "manifest.json").read_text()
        capsys.readouterr()
        assert main(["run", "--last-failed", str(run), "--no-progress", "--no-figures"]) == 1
        said = " ".join(capsys.readouterr().out.split())
        assert f"rerunning its {len(want)} failing case" in said
        again = vv.open_run(f"{run}-last-failed")
        assert sorted(again.case_ids) == sorted(want)
        assert (run / "manifest.json").read_text() == before
    assert main(["run", "--last-failed", str(out), "--out", str(out)]) == 2
    assert "is the run being rerun" in capsys.readouterr().err
    assert main(["run", "--last-failed", str(out), "pair-meo"]) == 2
