"""Every example in the README and in docs/ runs as written: each TOML block
parses (and a whole case file loads), each Python block runs, each
`vtxo-validate` command line parses with the CLI's own parser, and the
README's five-minute tour runs command by command, in order."""

import re
import shlex
import tomllib
from pathlib import Path

import pytest

from vtxo_validate.cli import _parser, main

ROOT = Path(__file__).resolve().parent.parent
PAGES = [ROOT / "README.md"] + sorted((ROOT / "docs").rglob("*.md"))


def blocks(lang):
    """(page, line, text) of every fenced block in ``lang``."""
    out = []
    for page in PAGES:
        text = page.read_text()
        for m in re.finditer(rf"^```{lang}\n(.*?)^```", text, re.S | re.M):
            out.append((page.relative_to(ROOT), text[:m.start()].count("\n") + 1, m.group(1)))
    return out


def _ids(items):
    return [f"{p}:{line}" for p, line, _ in items]


TOML, PYTHON, SH = blocks("toml"), blocks("python"), blocks("sh")


@pytest.mark.parametrize("page,line,text", TOML, ids=_ids(TOML))
def test_each_toml_example_parses(page, line, text, tmp_path):
    doc = tomllib.loads(text)
    if "family" in doc and "orbit" in doc:  # a whole case file: the registry loads it
        import vtxo_validate as vv
        (tmp_path / "c.toml").write_text(text)
        assert vv.load_cases(tmp_path, lazy=True)


def _commands(text):
    """The `vtxo-validate` command lines of a shell block (comments, `&&`
    chains and pipes split off; continuation lines joined)."""
    text = text.replace("\\\n", " ")
    out = []
    for raw in text.splitlines():
        line = raw.split(" #")[0].strip()
        for part in re.split(r"&&|\|\|?|;", line):
            part = part.strip().rstrip("&").strip()
            if part.startswith("vtxo-validate "):
                out.append(shlex.split(part)[1:])
    return out


SH_COMMANDS = [(p, line, " ".join(c)) for p, line, t in SH for c in _commands(t)]


def test_the_pages_hold_examples():
    """A collection over zero blocks would pass anything: there are blocks."""
    assert len(TOML) >= 5 and len(PYTHON) >= 2 and len(SH) >= 4 and len(SH_COMMANDS) >= 10


@pytest.mark.parametrize("page,line,cmd", SH_COMMANDS, ids=[f"{p}:{n}:{c[:40]}" for p, n, c in SH_COMMANDS])
def test_each_command_line_parses(page, line, cmd):
    """Every documented subcommand and flag exists (argparse exits 2 on an
    unknown one)."""
    _parser().parse_args(shlex.split(cmd))


def _front_commands(text):
    """The README's two commands, as a newcomer types them first (the
    `vtxo-validate` ones: the installs are the test environment's own)."""
    block = re.search(r"```sh\n(.*?)```", text, re.S).group(1)
    return _commands(block)


@pytest.mark.slow
def test_the_readme_path_runs_in_order_in_one_folder(tmp_path, monkeypatch, capsys):
    """The README's front command, then its tour, command by command, in
    one folder as a newcomer meets it: a checkout, where results/baseline
    is committed. The front command once wrote results/ itself, and the
    tour's `run --out results/main` was then refused (inside a run
    directory), with every later step failing after it."""
    import shutil
    text = (ROOT / "README.md").read_text()
    tour = re.search(r"## A five-minute tour.*?```sh\n(.*?)```", text, re.S).group(1)
    front = _front_commands(text)
    cmds = front + _commands(tour)
    assert [c[0] for c in front] == ["run"] and len(cmds) >= 7
    shutil.copytree(ROOT / "results" / "baseline", tmp_path / "results" / "baseline")
    monkeypatch.chdir(tmp_path)
    for argv in cmds:
        code = main(argv + (["--no-progress"] if argv[0] == "run" else []))
        assert code == 0, f"`vtxo-validate {' '.join(argv)}` exited {code}:\n{capsys.readouterr()}"
    assert (tmp_path / "results" / "latest" / "manifest.json").is_file()
    assert (tmp_path / "results" / "main" / "report.html").is_file()
    assert (tmp_path / "junit.xml").is_file()
    assert sorted(p.name for p in (tmp_path / "results" / "baseline").iterdir()) == \
        sorted(p.name for p in (ROOT / "results" / "baseline").iterdir())


def test_a_run_inside_a_run_names_a_fix_that_loses_nothing(tmp_path, monkeypatch, capsys):
    """An older run at results/ (around the committed baselines): the
    refusal of results/main now names a directory outside it, and warns
    that deleting results/ would delete the baselines."""
    import shutil
    shutil.copytree(ROOT / "results" / "baseline", tmp_path / "results" / "baseline")
    monkeypatch.chdir(tmp_path)
    assert main(["run", "drift-100m-gto", "--out", "results", "--no-progress", "--no-figures"]) == 0
    capsys.readouterr()
    assert main(["run", "drift-100m-gto", "--out", "results/main", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "e.g. --out results-main" in err and "do not delete results: it also holds results/baseline" in err, err


@pytest.mark.parametrize("page,line,text", PYTHON, ids=_ids(PYTHON))
def test_each_python_example_runs(page, line, text, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    exec(compile(text, f"{page}:{line}", "exec"), {})


def test_every_relative_link_resolves():
    bad = []
    for page in PAGES:
        for m in re.finditer(r"\]\(([^)#\s]+)(#[^)]*)?\)", page.read_text()):
            target = m.group(1)
            if not target.startswith(("http://", "https://")) and not (page.parent / target).exists():
                bad.append(f"{page.relative_to(ROOT)}: {target}")
    assert not bad, "\n".join(bad)
