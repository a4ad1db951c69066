"""Real-time scheduling for the control loop's process and the simulated rig's device threads.

On a shared two-core host a normally scheduled loop loses the processor to whatever else runs (the
reconstruction, the UI, a compiler): it wakes on time but waits for a core, and under load only a third of
its cycles start within 1 ms. Under the kernel's SCHED_FIFO policy a woken loop thread preempts every
normally scheduled task at once. The loop's process does little (a few ms of work per 10 ms cycle), and
the kernel keeps 5 % of each core for normal tasks whatever a real-time task does
(``/proc/sys/kernel/sched_rt_runtime_us``), so a loop at fault cannot lock the machine up.

Asking needs the right: root, ``CAP_SYS_NICE``, or an ``rtprio`` limit at least the priority
(``ulimit -r``; ``/etc/security/limits.conf``: ``@lab - rtprio 50``). Without it the loop runs with normal
scheduling and says so (:func:`request_realtime`'s note, the run's ``summary.json`` ``loop.scheduling``).
"""

from __future__ import annotations

import os


def request_realtime(priority: int) -> tuple[bool, str]:
    """Put the calling thread — and every thread it starts afterwards, which inherit the policy — under
    SCHED_FIFO at ``priority`` (1..98; 0 asks nothing). Returns ``(granted, note)``: the note says what
    the loop runs under, or why not and how to allow it."""
    if priority <= 0:
        return False, "normal scheduling ([rig] loop_realtime_priority = 0)"
    if not hasattr(os, "sched_setscheduler"):
        return False, "normal scheduling (this platform has no SCHED_FIFO)"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except PermissionError:
        limit = _rtprio_limit()
        return False, (
            f"normal scheduling: SCHED_FIFO priority {priority} not permitted (rtprio limit {limit}); "
            "allow it with an rtprio limit (ulimit -r, /etc/security/limits.conf) or CAP_SYS_NICE, "
            "or set [rig] loop_realtime_priority = 0 to stop asking"
        )
    except OSError as exc:
        return False, f"normal scheduling: SCHED_FIFO priority {priority} refused ({exc})"
    return True, f"SCHED_FIFO priority {priority}"


def _rtprio_limit() -> str:
    try:
        import resource

        soft, _hard = resource.getrlimit(resource.RLIMIT_RTPRIO)
    except (ImportError, AttributeError, OSError):
        return "unknown"
    return "unlimited" if soft == resource.RLIM_INFINITY else str(soft)
