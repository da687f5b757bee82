"""The run's figures, drawn beside the numerics.

A run computed in this process leaves a CPU idle on a multi-core machine;
:class:`FigureDrawer` starts one spawned process that imports matplotlib
while the batches compute and draws each family's figures as soon as the
family's first cases are done. Elsewhere (a pool or a cluster already uses
the CPUs, or one CPU) the figures are drawn here after the batches. Either
way the same function, :func:`vtxo_validate.plots.family_figures`, draws them.
"""

from vtxo_validate.constants import FIGURE_CASES


def _serve(conn, out_dir):
    """The drawing process: (family, results, n_total) messages until None."""
    import signal
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C
    from pathlib import Path

    from vtxo_validate.plots import family_figures
    paths = []
    while True:
        msg = conn.recv()
        if msg is None:
            break
        fam, results, n_total = msg
        paths += [str(p.relative_to(out_dir)) for p in family_figures(fam, results, Path(out_dir) / "figures",
                                                                       n_total=n_total)]
    conn.send(paths)
    conn.close()


class FigureDrawer:
    """Draws the figures of ``families`` ({family: [case_id, ...]}) into
    ``out_dir``, in a spawned process when ``parallel``, else in this one."""

    def __init__(self, out_dir, families, parallel):
        self.out_dir = str(out_dir)
        self.want = {f: ids[:FIGURE_CASES] for f, ids in families.items()}
        self.n_total = {f: len(ids) for f, ids in families.items()}
        self.have = {}
        self.sent = set()
        self.local = []
        self.proc = self.conn = None
        if parallel:
            import multiprocessing as mp
            ctx = mp.get_context("spawn")
            try:
                self.conn, child = ctx.Pipe()
                self.proc = ctx.Process(target=_serve, args=(child, self.out_dir), daemon=True)
                self.proc.start()
                child.close()
            except OSError:  # no process to spare (limits, sandbox): draw here instead
                self.proc = self.conn = None

    @property
    def keep(self):
        return [i for ids in self.want.values() for i in ids]

    def offer(self, case_id, result):
        """A finished case's result; a family is drawn once its cases are in."""
        self.have[case_id] = result
        for fam, ids in self.want.items():
            if fam not in self.sent and all(i in self.have for i in ids):
                self._draw(fam)

    def _lost(self):
        """The drawing process is gone: draw here from now on (and redo its families)."""
        self.abort()
        self.proc = self.conn = None
        redo, self.sent = self.sent, set()
        for fam in self.want:
            if fam in redo:
                self._draw(fam)

    def _draw(self, fam):
        self.sent.add(fam)
        results = [self.have[i] for i in self.want[fam]]
        if self.conn is not None:
            try:
                self.conn.send((fam, results, self.n_total[fam]))
            except (OSError, EOFError):
                self._lost()
        else:
            from pathlib import Path

            from vtxo_validate.plots import family_figures
            self.local += [str(p.relative_to(self.out_dir)) for p in
                           family_figures(fam, results, Path(self.out_dir) / "figures", n_total=self.n_total[fam])]

    def finish(self, load):
        """Draw what is left (``load(case_id)`` reads a case back from its
        files: a batch reused by a resume) and return the figure paths,
        relative to the run directory, in family order."""
        for fam, ids in self.want.items():
            if fam not in self.sent:
                for i in ids:
                    if i not in self.have:
                        self.have[i] = load(i)
                self._draw(fam)
        if self.conn is not None:
            try:
                self.conn.send(None)
                paths = self.conn.recv()
                self.proc.join(timeout=60)
                return paths
            except (OSError, EOFError):
                self._lost()
        return self.local

    def abort(self):
        if self.proc is not None and self.proc.is_alive():
            self.proc.kill()
            self.proc.join(timeout=10)
