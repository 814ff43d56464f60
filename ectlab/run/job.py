"""The one prelude of every Snakemake rule script (``workflow/scripts/*.py``).

Usage -- the first statement of a rule script, before anything heavy is imported::

    from ectlab.run.job import job

    snakemake = job(globals())          # the object Snakemake's `script:` injects

    from ectlab.data.demos import generate_demos   # noqa: E402  (after job(): threads are set)

    p = snakemake.params
    print(generate_demos(out_path=snakemake.output[0], ...))

:func:`job` does, in this order:

1. **Threads.**  ``OMP_NUM_THREADS``, ``OPENBLAS_NUM_THREADS`` and ``MKL_NUM_THREADS`` are set
   to the rule's ``threads:`` (so numpy's BLAS, MuJoCo and torch's intra-op pool, which read
   them when they load, use no more cores than the job was given), and
   ``OMP_WAIT_POLICY=PASSIVE`` unless set (idle OpenMP workers sleep instead of spinning on
   shared cores).  If torch is already imported its thread count is set directly as well.
2. **Headless plotting.**  ``MPLBACKEND=Agg`` unless set, so matplotlib never looks for a
   display (figure scripts need no ``matplotlib.use``).
3. **Log capture at the file-descriptor level.**  The rule's first ``log:`` file is opened
   (line-buffered) and duplicated onto file descriptors 1 and 2, and ``sys.stdout`` /
   ``sys.stderr`` are pointed at it: Python's ``print`` *and* C-level output (MuJoCo's and
   torch's warnings, OpenGL messages, ``os.write(1, ...)``) land in the job log.
4. **Failures stay visible.**  An uncaught exception writes its full traceback to the log
   and a one-line ``ectlab: <message>`` to the terminal Snakemake runs in (the original
   stderr, kept before step 3), so a bad input names itself without opening the log; the
   script exits non-zero as usual.

5. **Fault holds** (:func:`fault_hold`, for the kill -9 tests): with
   ``ECTLAB_FAULT_HOLD=[<rule>:]<point>[,...]`` set, a job that reaches a named point (in a
   job of ``<rule>`` only, if given: the rule :func:`job` was called for) prints
   ``ECTLAB_FAULT_HOLD: holding at <point> ...`` and waits there to be killed, so a test can
   kill it in a known state (a checkpoint written, an evaluation half done) instead of after
   a guessed delay.  Points: ``counterparts_replay`` (after the first counterpart replay,
   before any output is written), ``train_checkpoint`` (after the first intermediate
   checkpoint), ``evaluate_episode`` (after the first episode of a rollout, before any
   record is written).  Unset, nothing changes.

Import the heavy modules (numpy users, torch, mujoco, matplotlib) *after* the call, as
above; :func:`job` itself imports nothing beyond the standard library.  The same helper
works outside Snakemake for tests: pass any namespace holding an object with ``threads``
and ``log`` attributes under the name ``snakemake`` (or the object itself).
"""
from __future__ import annotations

import os
import sys
import traceback
from typing import Any, Mapping

__all__ = ["job", "THREAD_VARS", "HOLD_ENV", "HOLD_POINTS", "fault_hold"]

#: environment variables that cap the native thread pools (OpenMP, OpenBLAS, MKL)
THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def _set_threads(threads: int) -> None:
    n = int(threads)
    if n < 1:
        raise ValueError(f"a job needs at least one thread, got threads={threads!r}")
    for var in THREAD_VARS:
        os.environ[var] = str(n)
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    torch = sys.modules.get("torch")
    if torch is not None:                    # loaded before job(): set its pool directly
        torch.set_num_threads(n)


def _capture(log_path: str | os.PathLike) -> Any:
    """Point fds 1 and 2 and ``sys.stdout`` / ``sys.stderr`` at ``log_path``; returns a
    writable text stream on the original stderr (the terminal)."""
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (AttributeError, ValueError, OSError):
            pass
    console = os.fdopen(os.dup(2), "w", buffering=1, encoding="utf-8", errors="replace")
    log = open(log_path, "w", buffering=1, encoding="utf-8")
    os.dup2(log.fileno(), 1)
    os.dup2(log.fileno(), 2)
    sys.stdout = sys.stderr = log
    return console


def _excepthook(console):
    def hook(exc_type, exc, tb):
        traceback.print_exception(exc_type, exc, tb, file=sys.stderr)
        try:
            sys.stderr.flush()
            console.write(f"ectlab: {exc or exc_type.__name__}\n")
            console.flush()
        except (OSError, ValueError):
            pass
    return hook


def job(namespace: Mapping[str, Any] | Any) -> Any:
    """Prepare a rule script's process and return its ``snakemake`` object.

    ``namespace``: the script's ``globals()`` (which hold ``snakemake``, injected by the
    ``script:`` directive) or the ``snakemake`` object itself.  Sets the thread variables
    from ``snakemake.threads``, ``MPLBACKEND=Agg``, redirects fds 1/2 and
    ``sys.stdout``/``sys.stderr`` to ``snakemake.log[0]`` (when the rule has a log) and
    installs the failure hook described in the module docstring.
    """
    if isinstance(namespace, Mapping):
        if "snakemake" not in namespace:
            raise RuntimeError("ectlab.run.job.job(globals()): no `snakemake` object in the namespace; "
                               "run this script through a Snakemake `script:` rule")
        smk = namespace["snakemake"]
    else:
        smk = namespace
    global _RULE
    _RULE = getattr(smk, "rule", None)
    _set_threads(getattr(smk, "threads", 1))
    os.environ.setdefault("MPLBACKEND", "Agg")
    logs = list(getattr(smk, "log", []) or [])
    if logs:
        sys.excepthook = _excepthook(_capture(logs[0]))
    return smk


_RULE: str | None = None     # the rule of the job this process runs (set by job())

#: the environment variable naming the fault-hold points (module docstring, item 5)
HOLD_ENV = "ECTLAB_FAULT_HOLD"
HOLD_POINTS = ("counterparts_replay", "train_checkpoint", "evaluate_episode")


def fault_hold(point: str, what: str) -> None:
    """Wait here to be killed if ``$ECTLAB_FAULT_HOLD`` names ``point`` (module docstring,
    item 5); return at once otherwise.  An unknown point in the variable is an error."""
    if point not in HOLD_POINTS:
        raise ValueError(f"unknown fault-hold point {point!r} (known: {HOLD_POINTS})")
    wanted = [w.strip().rpartition(":") for w in os.environ.get(HOLD_ENV, "").split(",") if w.strip()]
    unknown = sorted({p for _, _, p in wanted} - set(HOLD_POINTS))
    if unknown:
        raise ValueError(f"{HOLD_ENV}={os.environ[HOLD_ENV]!r}: unknown point(s) {unknown} (known: {HOLD_POINTS})")
    if not any(p == point and (not rule or rule == _RULE) for rule, _, p in wanted):
        return
    import time
    print(f"{HOLD_ENV}: holding at {point} ({what}) until killed", flush=True)
    while True:
        time.sleep(3600)
