"""Real-time priority for a run's child process (``[run] rt_priority = true``).

:func:`request` asks the OS for ``SCHED_FIFO`` (a low real-time priority, so the kernel's RT
throttling and any higher-priority work keep the machine usable) and for its memory to stay
resident (``mlockall(MCL_CURRENT | MCL_FUTURE | MCL_ONFAULT)``: no page of the loop is swapped out).
``MCL_ONFAULT`` locks pages as they are first touched: without it, every later mapping (a
library's large virtual reservations, a thread stack) is populated whole when it is made, which
stalled a paced paper_fig5 run for 2 s at its first recorder flush; where the kernel lacks it
(before Linux 4.4) only the current pages are locked.  Either can be
refused (not root, no ``CAP_SYS_NICE`` / ``CAP_IPC_LOCK``, a container); the caller warns once and
the run goes on at normal priority.  Only the isolated child calls it (``cosim.engine.process.child``
sets ``cosim.engine.run._priority_hook``): the CLI's own process never changes its scheduling.
"""

from __future__ import annotations

import ctypes
import errno
import os
import resource

#: SCHED_FIFO priority asked for (1..99; low: above every normal process, below the kernel's RT threads)
FIFO_PRIORITY = 10
_MCL_CURRENT, _MCL_FUTURE, _MCL_ONFAULT = 1, 2, 4


def request(priority: int = FIFO_PRIORITY) -> list[str]:
    """Ask for SCHED_FIFO and locked memory for this process; what was refused (empty: all granted).

    Parameters
    ----------
    priority : int
        The SCHED_FIFO priority (1..99) asked for.

    Returns
    -------
    list of str
        One line per refused request (``"SCHED_FIFO priority 10: ..."``, ``"mlockall: ..."``).
    """
    refused = []
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, AttributeError) as exc:
        refused.append(f"SCHED_FIFO priority {priority}: {getattr(exc, 'strerror', None) or exc}")
    soft, _ = resource.getrlimit(resource.RLIMIT_MEMLOCK)
    if os.geteuid() != 0 and soft != resource.RLIM_INFINITY:
        # with MCL_FUTURE under a finite limit, a later allocation past it would fail: do not lock
        refused.append(f"mlockall: RLIMIT_MEMLOCK is {soft} bytes (ulimit -l unlimited, or run as root)")
    else:
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.mlockall(_MCL_CURRENT | _MCL_FUTURE | _MCL_ONFAULT) != 0 and (
                ctypes.get_errno() != errno.EINVAL or libc.mlockall(_MCL_CURRENT) != 0):
            refused.append(f"mlockall: {os.strerror(ctypes.get_errno())}")
    return refused
