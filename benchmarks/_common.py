"""Shared set-up of the benchmark scripts: one thread everywhere and one pinned core.

Call :func:`single_core` before numpy, numba or torch are imported."""
import os

THREAD_VARS = ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def single_core() -> str:
    """Set the thread variables to 1 and pin this process to its lowest allowed core.

    Returns a description for the printed header ("core 0" or why it is not pinned)."""
    for var in THREAD_VARS:
        os.environ[var] = "1"
    if not hasattr(os, "sched_setaffinity"):
        return "no (sched_setaffinity unavailable)"
    try:
        core = min(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {core})
        return f"core {core}"
    except OSError as exc:  # pragma: no cover
        return f"no ({exc})"


def cpu_name() -> str:
    """The CPU model from /proc/cpuinfo (for the printed header)."""
    import platform

    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def print_table(rows, target_width: int = 22) -> None:
    """The benchmarks' result table: rows of (figure, measured, target, ok) with ok True
    (PASS), False (FAIL) or None (information only)."""
    w = max(len(r[0]) for r in rows)
    print(f"  {'figure':<{w}}  {'measured':>12}  {'target':<{target_width}} result")
    print(f"  {'-' * w}  {'-' * 12}  {'-' * target_width} ------")
    for name, val, target, ok in rows:
        word = "" if ok is None else ("PASS" if ok else "FAIL")
        print(f"  {name:<{w}}  {val:>12}  {target:<{target_width}} {word}")
