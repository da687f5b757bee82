"""The terminal (issue 31, item 10): every line fits 80 columns in a pipe,
paths aside; the run table has a model column; each subcommand's --help has
a description, its exit codes and an example; a flag typo gets that
subcommand's usage; counts are grammatical; report prints a file:// URL;
heyoka's cache warnings stay off stdout; --scheduler '' is exit 2."""

import os
import subprocess
import sys

import pytest

from vtxo_validate.cli import main

from .campaign_cases import PAIR, write_cases
from .test_dispersion import DISP, _file

COMMANDS = ("cases", "models", "run", "gate", "compare", "report", "budget", "breakdown", "map", "analyze")


def _cli(*args, env=None, cwd=None):
    return subprocess.run([sys.executable, "-m", "vtxo_validate", *args], capture_output=True, text=True,
                          timeout=600, env={**os.environ, **(env or {})}, cwd=cwd)


def _fits(text, width=80):
    """The lines longer than ``width`` that hold no path."""
    return [x for x in text.splitlines() if len(x) > width and "/" not in x]


def test_every_line_fits_80_columns_in_a_pipe_paths_aside(tmp_path):
    d = _file(tmp_path / "mc", DISP.replace("samples = 12", "samples = 20"),
              extra='percentile = 90\nconfidence = 0.9\n[model]\nnames = ["calhoun-shah", "hcw"]')
    write_cases(d, pair=PAIR.replace("[gate]\n", '[model]\nnames = ["calhoun-shah", "koenig-j2"]\n[gate]\n', 1))
    out = tmp_path / "o"
    said = []
    for args in (("cases", "--cases", str(d)), ("run", "--cases", str(d), "--out", str(out), "--no-progress"),
                 ("gate", str(out)), ("gate", str(out), "--verbose"), ("report", str(out)),
                 ("compare", str(out), str(out), "--out", str(tmp_path / "c"))):
        r = _cli(*args)
        assert r.returncode in (0, 1), r.stderr
        said.append((args[0], r.stdout + r.stderr))
        assert not _fits(r.stdout + r.stderr), (args, _fits(r.stdout + r.stderr))
    run = dict(said)["run"]
    assert "model" in run.splitlines()[0] and " koenig-j2 " in run     # the run table's model column
    assert "(s)" not in "".join(x for _, x in said)                      # "1 case", never "1 case(s)"


@pytest.mark.parametrize("command", COMMANDS)
def test_each_subcommands_help_has_a_description_its_exit_codes_and_an_example(command, capsys):
    with pytest.raises(SystemExit):
        main([command, "--help"])
    text = capsys.readouterr().out
    assert "exit codes:" in text and "example:" in text and f"vtxo-validate {command}" in text.split("example:")[1]
    assert "  2  a usage or input error" in text
    usage, _, rest = text.partition("\n\n")
    assert rest.split("\n")[0].strip() and not rest.startswith("positional") and not rest.startswith("options")


def test_a_flag_typo_gets_that_subcommands_usage_and_the_nearest_flag(capsys):
    with pytest.raises(SystemExit) as e:
        main(["run", "--jbos", "2"])
    err = capsys.readouterr().err
    assert e.value.code == 2 and err.startswith("usage: vtxo-validate run ") and "did you mean --jobs" in err
    with pytest.raises(SystemExit) as e:
        main(["--versoin"])
    err = capsys.readouterr().err
    assert e.value.code == 2 and "did you mean --version" in err


def test_counts_are_grammatical(tmp_path, capsys):
    bad = write_cases(tmp_path / "bad", pair=PAIR.replace("ecc = 0.05", "ecc = 1.5"))
    assert main(["cases", "--cases", str(bad)]) == 2
    assert "vtxo-validate: 1 problem in the case files:" in capsys.readouterr().err


def test_report_prints_a_file_url(tmp_path, capsys):
    d = write_cases(tmp_path / "c", pair=PAIR)
    main(["run", "--cases", str(d), "--out", str(tmp_path / "o"), "--no-progress", "--no-figures"])
    capsys.readouterr()
    assert main(["report", str(tmp_path / "o")]) == 0
    assert capsys.readouterr().out.startswith(f"report: {(tmp_path / 'o' / 'report.html').resolve().as_uri()}\n")


def test_heyokas_cache_warnings_stay_off_stdout_with_one_line_naming_the_fix(tmp_path):
    """A cache path that is a file: heyoka logged a warning on stdout at each
    compile, in every process."""
    (tmp_path / "xdg").mkdir()
    (tmp_path / "xdg" / "heyoka").write_text("not a folder")
    d = write_cases(tmp_path / "c", pair=PAIR)
    r = _cli("run", "--cases", str(d), "--out", str(tmp_path / "o"), "--no-progress", "--no-figures", "--jobs", "2",
             "--batch-size", "1", env={"XDG_CACHE_HOME": str(tmp_path / "xdg")})
    assert r.returncode == 1, r.stderr
    assert "[heyoka" not in r.stdout and "[heyoka" not in r.stderr, r.stdout
    flat = " ".join(r.stderr.split())
    assert flat.count("heyoka's on-disk cache") == 1 and str(tmp_path / "xdg" / "heyoka") in flat
    assert "XDG_CACHE_HOME" in flat


def test_an_empty_scheduler_is_exit_2(capsys):
    with pytest.raises(SystemExit) as e:
        main(["run", "--scheduler", ""])
    assert e.value.code == 2 and "--scheduler: is empty" in capsys.readouterr().err
