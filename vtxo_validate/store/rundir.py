"""A run directory's ownership: what may be written where, the lock that
keeps two runs out of one directory, and what a finished run removes."""

import contextlib
import os
import platform
import sys
import tempfile
from pathlib import Path

from vtxo_validate.errors import RunError
from vtxo_validate.store.files import _umask, now_utc
from vtxo_validate.store.manifest import DATASET_DIRS, LOCK, MANIFEST, PARTS_DIR, read_manifest
from vtxo_validate.terminal import count

#: Names a run directory may hold besides its own files: ``baseline`` (the
#: committed baselines) and ``analysis`` (the default output of ``analyze``)
#: sit beside the default ``--out results``; a run never touches them.
_RUN_NAMES = {MANIFEST, LOCK, PARTS_DIR, "summary.csv", "checks.csv", "cases", "figures", "report.html",
              "baseline", "analysis", *DATASET_DIRS}


def prepare_out(out, flag="--out"):
    """Check and create a run directory; RunError naming ``flag`` otherwise.

    Refused: a path that is a file, one that cannot be created or written,
    and a non-empty directory that is not a vtxo-validate run (a run deletes
    its stale files, so it must not be pointed at a user's folder).
    """
    out = check_output_dir(out, flag, own_run=True)
    is_run = (out / MANIFEST).is_file() or (out / PARTS_DIR).is_dir()
    foreign = sorted(p.name for p in out.iterdir() if p.name not in _RUN_NAMES and not _is_tmp(p))
    if foreign and not is_run:
        raise RunError(f"{flag} {out}: not empty and not a vtxo-validate run directory (holds "
                       f"{', '.join(foreign[:3])}{', ...' if len(foreign) > 3 else ''}); "
                       "give a new or empty directory")
    if is_run:
        theirs = foreign_files(out)
        if theirs:
            raise RunError(f"{flag} {out}: holds {count(len(theirs), 'file')} the harness did not write "
                           f"({', '.join(str(p) for p in theirs[:3])}{', ...' if len(theirs) > 3 else ''}), "
                           "which the run would replace or delete; move them out of the run directory, or "
                           "give another --out")
    return out


def _is_tmp(p):
    """A temporary name of :func:`atomic_open` (or of the output probe)."""
    return p.name.startswith(".") and p.name.endswith(".tmp")


def _harness_figures(out):
    """The figures a finished run's manifest lists, or None where there is
    no readable manifest (an interrupted run: its figures/ is its own)."""
    try:
        return {Path(f).name for f in read_manifest(out)["files"] if f.startswith("figures/")}
    except RunError:
        return None


def foreign_files(out):
    """Paths (relative to ``out``) inside a run directory that the harness
    did not write there: anything at the top but its names
    (:data:`_RUN_NAMES`), anything in a case folder but case.json and
    timeseries.parquet, anything in figures/ but the run's PNGs, anything in
    .campaign/ but its parts. A run replaces or deletes only what it wrote,
    so it refuses to start over any of these."""
    out = Path(out)
    bad = [Path(p.name) for p in out.iterdir() if p.name not in _RUN_NAMES and not _is_tmp(p)]
    for name, want_dir in (("cases", True), ("figures", True), (PARTS_DIR, True), *((d, True) for d in DATASET_DIRS),
                           ("summary.csv", False),
                           ("checks.csv", False), ("report.html", False), (MANIFEST, False), (LOCK, False)):
        p = out / name
        if (p.exists() or p.is_symlink()) and (p.is_symlink() or p.is_dir() != want_dir):
            bad.append(Path(name))
    cdir = out / "cases"
    if cdir.is_dir() and not cdir.is_symlink():
        for c in cdir.iterdir():
            if c.is_symlink() or not c.is_dir():
                bad.append(c.relative_to(out))
                continue
            bad += [f.relative_to(out) for f in c.iterdir()
                    if not (f.name in ("case.json", "timeseries.parquet") and f.is_file() and not f.is_symlink())
                    and not _is_tmp(f)]
    fdir = out / "figures"
    if fdir.is_dir() and not fdir.is_symlink():
        mine = _harness_figures(out)
        bad += [f.relative_to(out) for f in fdir.iterdir()
                if not _is_tmp(f) and (f.suffix != ".png" or not f.is_file() or f.is_symlink()
                                       or (mine is not None and f.name not in mine))]
    pdir = out / PARTS_DIR
    if pdir.is_dir() and not pdir.is_symlink():
        bad += [f.relative_to(out) for f in pdir.iterdir()
                if not _is_tmp(f) and not (f.name.startswith("batch-") and f.suffix == ".json" and f.is_file())]
    for name in DATASET_DIRS:
        ddir = out / name
        if ddir.is_dir() and not ddir.is_symlink():
            bad += [f.relative_to(out) for f in ddir.iterdir()
                    if not _is_tmp(f) and not (f.name.startswith("batch-") and f.suffix == ".parquet"
                                               and f.is_file() and not f.is_symlink())]
    return sorted(bad)


def clear_temporaries(out):
    """Remove what a killed run left under temporary names (never renamed
    into place, so nothing reads them), in the run's own folders only."""
    out = Path(out)
    dirs = [out, out / "figures", out / PARTS_DIR, *(out / d for d in DATASET_DIRS)]
    if (out / "cases").is_dir():
        dirs += [p for p in (out / "cases").iterdir() if p.is_dir() and not p.is_symlink()]
    for d in dirs:
        if d.is_dir() and not d.is_symlink():
            for p in d.iterdir():
                if _is_tmp(p) and p.is_file():
                    p.unlink(missing_ok=True)


@contextlib.contextmanager
def run_lock(out):
    """Hold ``<out>/.lock`` (an advisory flock, released by the kernel when the
    process dies) for the duration of a run; a second run on the same
    directory gets RunError naming the holder."""
    import fcntl
    out = Path(out)
    path = out / LOCK
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666 & ~_umask())
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 300, 0).decode("utf-8", "replace").strip() or "another process"
            raise RunError(f"--out {out}: another run is writing this directory ({holder}); wait for it "
                           "to finish, or give another --out") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"pid {os.getpid()} on {platform.node()}, since {now_utc().isoformat()}".encode(), 0)
        yield
    finally:
        os.close(fd)


def remove_stale(out, case_ids, figures, keep_parts, keep_csv=True):
    """After a run: delete what an earlier run left that this one did not
    write (case folders of other cases, or all of them for a summary-only run;
    figures; a report; campaign parts of other batches and their summary
    dataset files; summary.csv and checks.csv unless ``keep_csv``). Only names the
    harness writes are touched: a folder that holds anything else (put
    there while the run ran; :func:`prepare_out` refuses it before) is left
    in place, and said so on stderr."""
    out = Path(out)
    keep = set(case_ids)
    cdir = out / "cases"
    if cdir.is_dir():
        for p in cdir.iterdir():
            if p.is_dir() and not p.is_symlink() and p.name not in keep:
                for name in ("case.json", "timeseries.parquet"):
                    (p / name).unlink(missing_ok=True)
                try:
                    p.rmdir()
                except OSError:
                    print(f"vtxo-validate: left {p} in place: it holds files the harness did not write",
                          file=sys.stderr)
        if not any(cdir.iterdir()):
            cdir.rmdir()
    fdir = out / "figures"
    if fdir.is_dir():
        keep_f = {Path(f).name for f in figures}
        for p in fdir.glob("*.png"):
            if p.name not in keep_f:
                p.unlink()
        if not any(fdir.iterdir()):
            fdir.rmdir()
    (out / "report.html").unlink(missing_ok=True)
    pdir = out / PARTS_DIR
    if pdir.is_dir():
        for p in pdir.glob("batch-*.json"):
            if p.name not in keep_parts:
                p.unlink()
    stems = {Path(n).stem for n in keep_parts}
    for name in DATASET_DIRS:
        ddir = out / name
        if ddir.is_dir() and not ddir.is_symlink():
            for p in ddir.glob("batch-*.parquet"):
                if p.stem not in stems:
                    p.unlink()
            if not any(ddir.iterdir()):
                ddir.rmdir()
    if not keep_csv:
        for name in ("summary.csv", "checks.csv"):
            (out / name).unlink(missing_ok=True)


def run_root(path):
    """The run directory at or above ``path`` (symbolic links resolved): the
    nearest folder holding a manifest.json or a campaign's .campaign folder;
    None outside every run."""
    p = Path(os.path.realpath(path))
    for q in (p, *p.parents):
        try:
            if (q / PARTS_DIR).is_dir() or _is_our_manifest(q / MANIFEST):
                return q
        except OSError:  # an unreadable folder on the way up holds no run we could vouch for
            continue
    return None


def _is_our_manifest(p):
    """Whether ``p`` is a manifest.json this harness wrote (a web project's
    manifest.json in a parent folder makes no run of it)."""
    if not p.is_file():
        return False
    with open(p, "rb") as fh:
        return b'"tool": "vtxo-validate"' in fh.read(4096)


def guard_output(path, flag, owns=(), run_dir=None):
    """Refuse, before any work, an output path inside a run directory.

    A run directory's files are the evidence its manifest vouches for; no
    command writes over them, nor puts anything else inside the run, except
    what it owns there: ``owns`` lists those first path components (the
    report's ``report.html``, ``analyze``'s ``analysis`` folder, the
    baselines' ``baseline`` folder). With ``run_dir``, an owned name counts
    only inside that run (a report owns its own run's page, not another's).
    Raises RunError naming ``flag`` and the run."""
    p = Path(os.path.realpath(path))
    root = run_root(p)
    if root is None:
        return
    rel = p.relative_to(root)
    mine = run_dir is None or Path(os.path.realpath(run_dir)) == root
    if rel.parts and rel.parts[0] in owns and mine:
        return
    what = "is a run directory" if not rel.parts else f"is inside the run directory {root} (at {rel})"
    raise RunError(f"{flag} {path}: {what}, whose files are evidence that its manifest vouches for; "
                   "write the output outside the run" + (f" (or to {root / owns[0]})" if owns and mine else ""))


def guard_case_files(path, flag, man):
    """Refuse an output path that is one of the case files a run's manifest
    records by digest (the inputs the run vouches for)."""
    p = os.path.realpath(path)
    for cf in man.get("case_files", []):
        if isinstance(cf, dict) and isinstance(cf.get("path"), str) and os.path.realpath(cf["path"]) == p:
            raise RunError(f"{flag} {path}: is the case file {cf['path']} that the run's manifest vouches for; "
                           "write the output elsewhere")


def check_output_dir(path, flag, owns=(), run_dir=None, own_run=False, guard=True):
    """Refuse, before any work, an output directory that is a file, cannot
    be created and written, or lies inside a run directory (see
    :func:`guard_output`); returns it as a Path. ``own_run``: the path is a
    run directory the caller is about to write (``run --out``), so only a
    run around it is refused."""
    p = Path(path)
    if own_run:
        outer = run_root(Path(os.path.realpath(p)).parent)
        if outer is not None:
            def shown(x):  # relative to the working directory where it lies under it
                rel = os.path.relpath(x)
                return rel if not rel.startswith("..") else str(x)
            keep = [x for x in ("baseline", "analysis") if (outer / x).exists()]
            raise RunError(f"{flag} {p}: is inside the run directory {shown(outer)}, whose files are evidence that "
                           f"its manifest vouches for; give a directory outside every run, e.g. --out "
                           f"{shown(outer.parent / (outer.name + '-' + p.name))}"
                           + (f" (do not delete {shown(outer)}: it also holds "
                              f"{', '.join(shown(outer / k) for k in keep)})" if keep else ""))
    elif guard:
        guard_output(p, flag, owns, run_dir)
    if p.exists() and not p.is_dir():
        raise RunError(f"{flag} {p}: is a file, not a directory; give a directory (it is created if missing)")
    try:
        p.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".probe.", suffix=".tmp", dir=p)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise RunError(f"{flag} {p}: cannot write there ({exc.strerror}); give a directory you can write") from None
    return p


def check_output_file(path, flag, owns=(), run_dir=None):
    """Refuse, before any work, an output file path that is a directory, whose
    folder cannot be written, or that lies inside a run directory (see
    :func:`guard_output`); returns it as a Path."""
    p = Path(path)
    guard_output(p, flag, owns, run_dir)
    if p.is_dir():
        raise RunError(f"{flag} {p}: is a directory; give a file name, e.g. {p / 'out'}")
    parent = p.parent if str(p.parent) else Path(".")
    check_output_dir(parent, f"{flag} {p}: its folder", guard=False)
    return p


class undo_new_dir:
    """A context for a command that creates its output folder up front
    (:func:`check_output_dir`) and may then be refused: a folder it created
    and left empty is removed on the way out of an error, so a refused
    command leaves nothing behind."""

    def __init__(self, path):
        self.path = None if path is None else Path(path)
        self.new = self.path is not None and not self.path.exists()

    def __enter__(self):
        return self

    def __exit__(self, kind, exc, tb):
        if kind is not None and self.new and self.path.is_dir() and not any(self.path.iterdir()):
            try:
                self.path.rmdir()
            except OSError:
                pass
        return False
