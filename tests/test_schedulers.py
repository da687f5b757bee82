"""A Dask scheduler that is not one, has no workers, cannot be reached by
its scheme, or is lost mid-run: each ends in exit 2 naming the address
(never a hang, never exit 3), and a lost run resumes with the same command.
Every process these tests start takes a free port, dashboard included."""

import json
import shutil
import socket
import subprocess
import sys
import threading
import time

import pytest

from vtxo_validate.cli import main
from vtxo_validate.pipeline import executors

from .campaign_cases import write_cases

pytest.importorskip("distributed")


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def cases(tmp_path):
    from .campaign_cases import SWEEP
    return write_cases(tmp_path / "cases", sweep=SWEEP)


@pytest.mark.slow
def test_a_tcp_server_that_is_not_dask_is_exit_2_naming_the_address(cases, tmp_path, capsys, monkeypatch):
    """It hung forever with no message (Dask's own connect timeout does not
    cover the handshake)."""
    monkeypatch.setattr(executors, "SCHEDULER_ANSWER_S", 1.0)
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(8)
    held = []
    threading.Thread(target=lambda: [held.append(srv.accept()) for _ in range(8)], daemon=True).start()
    addr = f"tcp://127.0.0.1:{srv.getsockname()[1]}"
    t0 = time.monotonic()
    assert main(["run", "--cases", str(cases), "--out", str(tmp_path / "o"), "--scheduler", addr]) == 2
    assert time.monotonic() - t0 < 30
    err = capsys.readouterr().err
    assert f"--scheduler {addr}: no Dask scheduler answered within 1 s" in err, err
    srv.close()


@pytest.mark.parametrize("addr,why", [("ucx://127.0.0.1:8786", "needs UCX"),
                                      ("tls://127.0.0.1:8786", "tls:// needs Dask's TLS configuration"),
                                      ("inproc://x", "reaches only this process"),
                                      ("foo://127.0.0.1:8786", "is not one Dask knows")])
def test_unsupported_schemes_are_exit_2(cases, tmp_path, capsys, addr, why):
    """ucx:// and tls:// without their set-up ended in exit 3 (TypeError)."""
    assert main(["run", "--cases", str(cases), "--out", str(tmp_path / "o"), "--scheduler", addr]) == 2
    err = capsys.readouterr().err
    assert f"--scheduler {addr}: " in err and why in err and "tcp://host:8786" in err, err


def _scheduler(port, log):
    dask = shutil.which("dask") or pytest.fail("the dask command is not installed (pip install 'vtxo-validate[dask]')")
    return subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port", str(port), "--dashboard-address",
                             f"127.0.0.1:{_free_port()}", "--no-show"], stdout=log, stderr=log)


def _worker(addr, log):
    return subprocess.Popen([shutil.which("dask"), "worker", addr, "--nthreads", "1", "--no-dashboard",
                             "--memory-limit", "0"], stdout=log, stderr=log)


def _answers(addr, deadline_s=60):
    t = time.monotonic() + deadline_s
    while time.monotonic() < t:
        try:
            executors._identity(addr, 2.0)
            return
        except Exception:
            time.sleep(0.3)
    pytest.fail(f"no scheduler at {addr}")


def _stop(procs):
    for p in procs:
        p.kill()
    for p in procs:
        p.wait(timeout=30)


@pytest.mark.slow
def test_a_scheduler_without_workers_is_exit_2_within_the_stated_time(cases, tmp_path, capsys, monkeypatch):
    """`run` waited silently forever."""
    monkeypatch.setattr(executors, "WORKER_WAIT_S", 2.0)
    port = _free_port()
    addr = f"tcp://127.0.0.1:{port}"
    with open(tmp_path / "dask.log", "wb") as log:
        procs = [_scheduler(port, log)]
        try:
            _answers(addr)
            assert main(["run", "--cases", str(cases), "--out", str(tmp_path / "o"), "--scheduler", addr]) == 2
        finally:
            _stop(procs)
    err = capsys.readouterr().err
    assert f"--scheduler {addr}: no worker joined the scheduler within 2 s" in err and "dask worker" in err, err


@pytest.mark.slow
def test_a_scheduler_lost_mid_run_is_exit_2_and_the_same_command_resumes(cases, tmp_path):
    """The scheduler killed while batches run: exit 3 (CancelledError)
    before; now exit 2 saying the same command resumes, and it does, reusing
    the batches that finished."""
    from .campaign_cases import SWEEP
    # 120 one-case batches: the scheduler is killed after the first finishes, long before the last.
    cases = write_cases(tmp_path / "many", sweep=SWEEP.replace('[sweep]\n', '[sweep]\n"orbit.ta_deg" = {start = 0, '
                                                                            'stop = 19, step = 1}\n'))
    port = _free_port()
    addr = f"tcp://127.0.0.1:{port}"
    out = tmp_path / "o"
    cmd = [sys.executable, "-m", "vtxo_validate", "run", "--cases", str(cases), "--out", str(out), "--scheduler", addr,
           "--batch-size", "1", "--no-figures", "--no-progress"]
    log = open(tmp_path / "dask.log", "wb")
    procs = [_scheduler(port, log)]
    try:
        _answers(addr)
        procs.append(_worker(addr, log))
        run = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        deadline = time.monotonic() + 240
        while not (out / ".campaign").is_dir() or len(list((out / ".campaign").glob("*.json"))) < 1:
            assert run.poll() is None and time.monotonic() < deadline, "the run ended before a batch finished"
            time.sleep(0.05)
        procs[0].kill()                            # the scheduler, mid-run
        _, err = run.communicate(timeout=240)
        assert run.returncode == 2, err
        assert f"--scheduler {addr}: the Dask scheduler was lost mid-run" in err and "re-run the same command" in err
        saved = len(list((out / ".campaign").glob("*.json")))
        _stop(procs)
        procs = [_scheduler(port, log)]
        _answers(addr)
        procs.append(_worker(addr, log))
        again = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
        assert again.returncode in (0, 1), again.stderr
        man = json.loads((out / "manifest.json").read_text())
        assert man["settings"]["reused_batches"] >= saved >= 1
    finally:
        _stop(procs)
        log.close()
