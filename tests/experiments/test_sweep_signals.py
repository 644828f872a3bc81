"""A parallel sweep interrupted by Ctrl-C says so in one line (the workers' tracebacks were 47-63 lines) and
stops its workers at once (they went on with their cases for a minute), and after a kill -9 of the sweep its
workers do not live on."""

import os
import signal
import subprocess
import sys
import time

import pytest

SWEEP = [sys.executable, "-m", "study", "sweep", "--pipeline", "simplified:flarm=azimuth,solver=lstsq",
         "--plan", "0:330:30", "--elevation", "45", "--jobs", "2"]
#: Cases of about a minute each (2001 samples of the azimuth diagnostic at ~31 ms a sample): a sweep that
#: waited for its workers' cases after Ctrl-C could not end within INTERRUPT_GUARD_S.
LONG_CASES = ["--law", "cycloidal", "--distance", "0.05", "--duration", "2.0"]
#: A guard against a hang, not a timing: a sweep that stops its workers ends within a few seconds even on a
#: loaded machine; one that lets them finish their cases takes a minute or more.
INTERRUPT_GUARD_S = 30


def children(pid: int) -> list[int]:
    """The live processes whose parent is ``pid`` (Linux /proc)."""
    out = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as fh:
                    fields = fh.read().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid and fields[0] != "Z":
                out.append(int(entry))
    return out


def workers_of(pid: int) -> list[int]:
    """The pool's worker processes among the children of ``pid`` (not multiprocessing's resource tracker)."""
    out = []
    for child in children(pid):
        try:
            with open(f"/proc/{child}/cmdline", "rb") as fh:
                cmdline = fh.read()
        except OSError:
            continue
        if b"resource_tracker" not in cmdline:
            out.append(child)
    return out


def _sigint_as_at_a_terminal() -> None:
    """In the sweep's process, before exec: SIGINT at its default, as in a terminal's foreground job. A process
    started from a background job of a non-interactive shell (``make test &``, a CI script's ``cmd &``)
    inherits SIGINT ignored, and Python then installs no KeyboardInterrupt handler: the sweep never saw the
    test's Ctrl-C (seen: 'still running 30 s after Ctrl-C', SigIgn bit 2 set in /proc/PID/status)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def start(tmp_path, extra=()):
    proc = subprocess.Popen([*SWEEP, *extra, "--out", str(tmp_path / "sweep")], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True,
                            preexec_fn=_sigint_as_at_a_terminal)
    deadline = time.monotonic() + 60
    # wait until both workers run (the spawn start-up imports numpy, scipy and the model)
    while time.monotonic() < deadline and len([c for c in children(proc.pid) if children(c) == []]) < 2:
        time.sleep(0.2)
    time.sleep(1.0)  # into their first case
    return proc


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_ctrl_c_is_one_line_and_stops_every_worker(tmp_path):
    """Regression: the workers were not stopped (the pool had forgotten them when they were terminated), so
    the sweep printed 'error: interrupted' and went on until they had finished their cases."""
    proc = start(tmp_path, LONG_CASES)
    workers = workers_of(proc.pid)
    assert len(workers) >= 2, "the sweep started fewer than two workers"
    proc.send_signal(signal.SIGINT)
    try:
        _, err = proc.communicate(timeout=INTERRUPT_GUARD_S)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
        pytest.fail(f"the sweep was still running {INTERRUPT_GUARD_S} s after Ctrl-C")
    assert proc.returncode == 130
    assert err.strip() == "error: interrupted", err
    # every worker is gone once the sweep has exited (none was left to finish its case)
    assert not [w for w in workers if _alive(w)]
    assert not list((tmp_path / "sweep" / "cases").glob("*.done.json"))  # no case had time to finish


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_workers_die_with_the_sweep(tmp_path):
    proc = start(tmp_path)
    workers = children(proc.pid)
    assert workers, "the sweep started no worker"
    proc.kill()
    proc.wait(timeout=10)
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and any(_alive(w) for w in workers):
        time.sleep(0.2)
    assert not [w for w in workers if _alive(w)]


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False
