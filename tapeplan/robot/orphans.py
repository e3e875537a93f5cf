"""The start-pose search's processes end with the verb's process, however it ends.

The search's workers fork from a fork server that the verb's process starts
(``robot.search.worker_context``).  SIGINT and SIGTERM end the verb cleanly and its ``search``
ends the workers; SIGKILL (the out-of-memory killer, many job cancels) ends the verb's process at
once, and nothing of it runs.  Then:

- each worker: a thread waits on the read end of a pipe whose only write end the verb's process
  holds (``exit_when_closed``).  The kernel closes it when that process ends, the read sees EOF
  and the worker exits, within milliseconds, on any platform.  The pool's own pipes cannot tell:
  every worker holds both ends of its call queue, so a worker waiting for work waited forever.
- the fork server: the standard library ends it once every holder of its "alive" pipe — the
  verb's process and the workers — is gone; but while it imports its preload (the numba warm-up
  of ``verbs.search_worker``, seconds) it does not look.  On Linux it asks the kernel for a signal
  when its parent ends (``end_with_parent``, PR_SET_PDEATHSIG), which ends it then too.
- the resource tracker (it unlinks the pool's named semaphores once every process that could use
  them is gone) would warn of "leaked semaphore objects" after a SIGKILL: it is started without
  that warning (``quiet_resource_tracker``); it unlinks them just the same.
"""

from __future__ import annotations

import os
import signal
import sys
import threading

#: The native libraries that have started threads of their own in this process, which Python
#: does not see (``native_threads_started``): a process forked from one holding such a pool may
#: block on its locks — a search worker forked after OpenCASCADE's STEP read blocked forever
#: (``robot.search.can_fork_workers``).
_NATIVE_THREADS: list[str] = []


def native_threads_started(library: str) -> None:
    """Record that ``library`` runs threads of its own in this process from now on."""
    if library not in _NATIVE_THREADS:
        _NATIVE_THREADS.append(library)


def native_threads() -> tuple[str, ...]:
    """The native libraries recorded as running threads of their own in this process."""
    return tuple(_NATIVE_THREADS)


#: The signal the kernel sends the fork server when its parent ends (Linux).
PARENT_GONE_SIGNAL = signal.SIGUSR1
#: Exit code of a worker whose verb's process has gone.
ORPHAN_EXIT = 1


def exit_when_closed(reader) -> None:
    """End this process as soon as ``reader`` (a multiprocessing Connection, the read end of a
    pipe nobody writes to) sees EOF: when the process holding the write end has ended."""

    def wait():
        try:
            reader.poll(None)
        except OSError:
            pass
        os._exit(ORPHAN_EXIT)

    threading.Thread(target=wait, name="tapeplan-parent-watch", daemon=True).start()


def end_with_parent() -> bool:
    """Ask the kernel (Linux: prctl PR_SET_PDEATHSIG) to signal this process when its parent ends,
    and end it then.  The signal also comes when the parent's *thread* that started this process
    ends, so it ends the process only if the parent has really gone (getppid changed).  False
    where the platform has no such call (the fork server then ends on its alive pipe, above)."""
    if not sys.platform.startswith("linux"):
        return False
    import ctypes

    try:
        libc = ctypes.CDLL(None, use_errno=True)
        parent = os.getppid()

        def gone(signum, frame):
            if os.getppid() != parent:
                os._exit(0)

        signal.signal(PARENT_GONE_SIGNAL, gone)
        PR_SET_PDEATHSIG = 1
        if libc.prctl(PR_SET_PDEATHSIG, int(PARENT_GONE_SIGNAL), 0, 0, 0) != 0:
            return False
    except (OSError, AttributeError):
        return False
    if os.getppid() != parent:  # the parent ended before the request was made
        os._exit(0)
    return True


def quiet_abandoned_starts() -> None:
    """The fork server prints the traceback of a child that fails before it runs (sys.excepthook).
    A worker whose start the verb's process abandoned — interrupted while it started it — fails
    so, reading what it was sent: cut short (EOFError) or naming semaphores the verb's process
    has unlinked on its way out (FileNotFoundError).  Those stay silent: the verb has said what
    happened.  (A worker that cannot start while the verb runs on is still its error: the pool
    breaks, ``search`` raises WorkerFailed.)"""
    default = sys.excepthook

    def hook(kind, value, tb):
        frames, t = [], tb
        while t is not None:
            frames.append(t.tb_frame.f_code)
            t = t.tb_next
        starting = any(f.co_name == "_main" and f.co_filename.endswith("spawn.py") for f in frames)
        if starting and issubclass(kind, (EOFError, FileNotFoundError)):
            return
        default(kind, value, tb)

    sys.excepthook = hook


def quiet_resource_tracker() -> None:
    """Start multiprocessing's resource tracker (if it is not running yet) without its "leaked
    semaphore objects" warning, which a SIGKILL of the verb's process would print on the
    terminal after the verb has gone; the tracker still unlinks the semaphores."""
    from multiprocessing import resource_tracker

    quiet = "ignore:resource_tracker:UserWarning"
    sys.warnoptions.append(quiet)  # read by the tracker's command line, once, when it starts
    try:
        resource_tracker.ensure_running()
    finally:
        sys.warnoptions.remove(quiet)
