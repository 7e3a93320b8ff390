"""Real-time priority for a run's child process (``[run] rt_priority = true``).

:func:`request` asks the OS for ``SCHED_FIFO`` (a low real-time priority, so the kernel's RT
throttling and any higher-priority work keep the machine usable) and for all memory to stay
resident (``mlockall(MCL_CURRENT | MCL_FUTURE)``: no page fault in the paced loop).  Either can be
refused (not root, no ``CAP_SYS_NICE`` / ``CAP_IPC_LOCK``, a container); the caller warns once and
the run goes on at normal priority.  Only the isolated child calls it (``cosim.engine.process.child``
sets ``cosim.engine.run._priority_hook``): the CLI's own process never changes its scheduling.
"""

from __future__ import annotations

import ctypes
import os
import resource

#: SCHED_FIFO priority asked for (1..99; low: above every normal process, below the kernel's RT threads)
FIFO_PRIORITY = 10
_MCL_CURRENT, _MCL_FUTURE = 1, 2


def request(priority: int = FIFO_PRIORITY) -> list[str]:
    """Ask for SCHED_FIFO and locked memory for this process; what was refused (empty: all granted)."""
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
        if libc.mlockall(_MCL_CURRENT | _MCL_FUTURE) != 0:
            refused.append(f"mlockall: {os.strerror(ctypes.get_errno())}")
    return refused
