"""What every worker process that ``learned/`` forks does, in one place: training ranks
(``learned/parallel.py``) and rollout workers (``learned/rollout_workers.py``).

The rules are the same for both. A terminal's Ctrl-C reaches the whole process group, so a
child ignores SIGINT and leaves the decision to stop to its parent. A child must never outlive
its parent, however the parent ends (an error, a kill), or it would keep a core busy and hold
files open. And the parent, on its way out, stops whatever children are still running.
"""

from __future__ import annotations

import ctypes
import os
import signal
import threading
import time

PR_SET_PDEATHSIG = 1
PARENT_POLL_S = 0.5


def guard_child(parent: int) -> None:
    """Call first in a child of ``parent``: ignore SIGINT, and exit when the parent is gone.

    On Linux the kernel kills the child when its parent exits (``PR_SET_PDEATHSIG``); elsewhere
    (and as a second line on Linux) a daemon thread polls the parent id and exits the process.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL))
    except (OSError, AttributeError):
        pass

    def watch_parent() -> None:
        while os.getppid() == parent:
            time.sleep(PARENT_POLL_S)
        os._exit(1)

    threading.Thread(target=watch_parent, daemon=True).start()


def stop_children(children: list, grace_s: float = 5.0, terminate: bool = True) -> None:
    """Stop ``children`` (multiprocessing processes): SIGTERM those still running (unless
    ``terminate`` is False: they were told to stop some other way), wait up to ``grace_s``
    for each, then kill any that linger."""
    if terminate:
        for child in children:
            if child.is_alive():
                child.terminate()
    for child in children:
        child.join(grace_s)
    for child in children:
        if child.is_alive():
            child.kill()
            child.join()
