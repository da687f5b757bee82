"""Where a campaign's batches run: this process, a local pool of spawned
workers that die with the campaign, or a Dask cluster (any
``concurrent.futures.Executor``)."""

import os
import time

from vtxo_validate.errors import RunError
from vtxo_validate.pipeline.limits import cpu_count


def _init_worker(parent_pid):
    """Pool-worker initializer: die with the parent, and one truth thread per
    worker (the satkit truth otherwise runs a thread per CPU, and the workers
    already fill the CPUs)."""
    _die_with_parent(parent_pid)
    from truth import satkit_backend
    satkit_backend.THREADS = 1


def _die_with_parent(parent_pid):
    """Pool-worker initializer: end this worker when the campaign's process
    ends, however it ends (SIGKILL included), so no worker outlives it holding
    its pipes. Linux delivers SIGKILL on the parent's death (prctl
    PR_SET_PDEATHSIG); elsewhere a watchdog thread polls the parent pid."""
    import signal
    import threading
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C and shuts the pool down
    try:
        import ctypes
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG = 1
    except (OSError, AttributeError):
        pass
    if os.getppid() != parent_pid:  # the parent died before prctl took effect
        os._exit(1)

    def watch():
        while True:
            time.sleep(1.0)
            if os.getppid() != parent_pid:
                os._exit(1)
    threading.Thread(target=watch, daemon=True).start()


def make_executor(jobs, scheduler=None, n_batches=None):
    """(executor or None, workers, close) for ``--jobs`` / ``--scheduler``.

    ``jobs`` must be >= 1 and is capped at the CPU count (more processes
    than CPUs only add memory) and at the number of batches."""
    if scheduler:
        try:
            from dask.distributed import Client
        except ImportError:
            raise RunError(f"--scheduler {scheduler}: needs Dask, which is not installed; "
                           "install the extra: python3 -m pip install 'vtxo-validate[dask]'") from None
        try:
            client = Client(scheduler)  # waits distributed.comm.timeouts.connect (Dask config)
        except (OSError, TimeoutError, ValueError) as exc:
            raise RunError(f"--scheduler {scheduler}: cannot reach the Dask scheduler ({exc}); "
                           "check the address (tcp://host:8786) and that the scheduler runs") from None
        workers = max(1, sum(w.get("nthreads", 1) for w in client.scheduler_info()["workers"].values()))
        return client.get_executor(), workers, client.close
    jobs = min(jobs, cpu_count())
    if n_batches is not None:
        jobs = min(jobs, n_batches)
    if jobs <= 1:
        return None, 1, lambda: None
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor
    ex = ProcessPoolExecutor(max_workers=jobs, mp_context=multiprocessing.get_context("spawn"),
                             initializer=_init_worker, initargs=(os.getpid(),))

    def close():
        ex.shutdown(wait=not getattr(ex, "_killed", False), cancel_futures=True)
    return ex, jobs, close
