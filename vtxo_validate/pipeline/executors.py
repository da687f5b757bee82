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


#: How long ``--scheduler`` waits for the scheduler to answer, and for a
#: first worker to join it, before it gives up with exit 2 naming the address.
SCHEDULER_ANSWER_S = 10.0
WORKER_WAIT_S = 60.0
#: The address schemes a campaign can use without set-up of its own: Dask's
#: TCP (a bare host:port is TCP too). tls:// needs Dask's TLS configuration.
SCHEMES = ("tcp",)


def _scheme(address):
    return address.split("://", 1)[0].lower() if "://" in address else "tcp"


def check_scheduler_address(scheduler):
    """Refuse, before any connection, an address whose scheme the campaign
    cannot use here (ucx:// without UCX, tls:// without Dask's TLS
    configuration, inproc://, ws://, anything else)."""
    scheme = _scheme(scheduler)
    if scheme in SCHEMES:
        return
    if scheme == "tls":
        import dask
        if dask.config.get("distributed.comm.tls.ca-file", None) and \
                dask.config.get("distributed.comm.tls.client.cert", None):
            return
        raise RunError(f"--scheduler {scheduler}: tls:// needs Dask's TLS configuration (distributed.comm.tls.ca-file "
                       "and distributed.comm.tls.client.cert, in ~/.config/dask/ or DASK_DISTRIBUTED__COMM__TLS__* "
                       "variables); set it, or use tcp://host:8786")
    why = {"ucx": "needs UCX (ucx-py) and a UCX-enabled cluster", "inproc": "reaches only this process",
           "ws": "needs the scheduler's websocket set-up", "wss": "needs the scheduler's websocket and TLS set-up"}
    raise RunError(f"--scheduler {scheduler}: the {scheme}:// scheme {why.get(scheme, 'is not one Dask knows')}; "
                   "give the scheduler's TCP address, tcp://host:8786")


def _identity(scheduler, timeout):
    """The scheduler's answer to Dask's ``identity`` call within ``timeout``
    seconds, asked on a connection of its own (a thread with its own event
    loop, so an API caller's running loop is never touched): a server that
    is not a Dask scheduler, or none, cannot hang the campaign."""
    import asyncio
    import threading
    box = {}

    async def ask():
        from distributed.comm import connect
        comm = await asyncio.wait_for(connect(scheduler, timeout=timeout), timeout)
        try:
            await asyncio.wait_for(comm.write({"op": "identity"}), timeout)
            return await asyncio.wait_for(comm.read(), timeout)
        finally:
            comm.abort()

    def run():
        try:
            box["answer"] = asyncio.run(ask())
        except BaseException as exc:  # noqa: BLE001 (reported below, whatever it is)
            box["error"] = exc
    t = threading.Thread(target=run, daemon=True, name="vtxo-scheduler-probe")
    t.start()
    t.join(2 * timeout + 5.0)
    answer = box.get("answer")
    if not isinstance(answer, dict) or answer.get("type") != "Scheduler":
        exc = box.get("error")
        why = f" ({type(exc).__name__}{': ' + str(exc) if str(exc) else ''})" if exc is not None else ""
        raise RunError(f"--scheduler {scheduler}: no Dask scheduler answered within {timeout:g} s{why}: nothing "
                       "listens there, or what listens is not a Dask scheduler; check the address (tcp://host:8786) "
                       "and that `dask scheduler` runs there")
    return answer


def make_executor(jobs, scheduler=None, n_batches=None):
    """(executor or None, workers, close) for ``--jobs`` / ``--scheduler``.

    ``jobs`` must be >= 1 and is capped at the CPU count (more processes
    than CPUs only add memory) and at the number of batches. A scheduler is
    checked before the campaign starts: its address's scheme, an answer to
    Dask's identity call within SCHEDULER_ANSWER_S, and a first worker
    within WORKER_WAIT_S; each failure is a RunError (exit 2) naming the
    address."""
    if scheduler:
        try:
            from dask.distributed import Client
        except ImportError:
            raise RunError(f"--scheduler {scheduler}: needs Dask, which is not installed; "
                           "install the extra: python3 -m pip install 'vtxo-validate[dask]'") from None
        check_scheduler_address(scheduler)
        _identity(scheduler, SCHEDULER_ANSWER_S)
        try:
            client = Client(scheduler, timeout=SCHEDULER_ANSWER_S)
        except (OSError, TimeoutError, ValueError, TypeError) as exc:
            raise RunError(f"--scheduler {scheduler}: cannot reach the Dask scheduler ({exc}); "
                           "check the address (tcp://host:8786) and that the scheduler runs") from None
        try:
            client.wait_for_workers(1, timeout=WORKER_WAIT_S)
        except (TimeoutError, OSError) as exc:  # distributed's WorkerStartTimeoutError is a TimeoutError
            client.close()
            raise RunError(f"--scheduler {scheduler}: no worker joined the scheduler within {WORKER_WAIT_S:g} s "
                           f"({type(exc).__name__}); start one: dask worker {scheduler} --nthreads 1") from None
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


def lost_scheduler(exc):
    """Whether ``exc``, raised while a campaign waited on a Dask cluster,
    means the cluster went away (the scheduler killed or unreachable): its
    futures are cancelled, or its connection closed. Nothing else is taken
    for it (a full disk is an OSError of its own, reported as such)."""
    from concurrent.futures import CancelledError
    if isinstance(exc, CancelledError):
        return True
    try:
        from distributed.comm.core import CommClosedError
    except ImportError:  # pragma: no cover (no Dask: no cluster to lose)
        return False
    return isinstance(exc, CommClosedError)


def lost_scheduler_error(scheduler):
    return RunError(f"--scheduler {scheduler}: the Dask scheduler was lost mid-run; the batches that finished are "
                    "saved: start the scheduler and its workers again and re-run the same command, which resumes "
                    "from them")
