"""Evaluation episodes across processes: rollout workers, one torch thread each.

Two cores run two lock-step rollouts faster than one rollout with two torch threads: a
decision's matrices are small (tens of rows, 128 wide), so a second OpenMP thread mostly
waits, while the env, the featurisation and the Python around the forward do not use it at
all. So ``rollout(..., workers=N)`` forks N processes that each run the ordinary single-process
loop over a share of the episodes, pulling the next (seed, episode) from a shared counter as
an env frees up (a worker whose episodes end early takes more), and send each outcome back.

Forked, not spawned: the workers inherit the policy, tokenizer and env factory (closures
included) without pickling them, and start in milliseconds. The parent only collects.
Interrupts: the workers ignore SIGINT (a terminal's Ctrl-C reaches the whole process group),
the parent turns it into KeyboardInterrupt and terminates them; a worker also dies with its
parent (``learned/child_processes.py``, and a check of its parent id before each episode),
so no worker outlives an evaluation however it ends. Nothing is written until every episode is
in, so an interrupted evaluation leaves no partial output.
"""

from __future__ import annotations

import multiprocessing
import os
import queue
import traceback
from collections.abc import Callable, Iterator

from learned.child_processes import guard_child, stop_children
from symplan.errors import SymplanError, UsageError

Tasks = Iterator[tuple[int, int]]
Emit = Callable[..., None]  # (outcome, task key, oracle length)
Work = Callable[[Tasks, Emit], None]
POLL_S = 0.5  # how often the parent checks that its workers are alive while it waits


def usable_workers(episodes: int) -> int:
    """The default worker count: the CPUs this process may run on (``os.sched_getaffinity``,
    which a container's or ``taskset``'s limit narrows; ``os.cpu_count`` where it does not
    exist), at most ``episodes``, and 1 without the 'fork' start method."""
    if "fork" not in multiprocessing.get_all_start_methods():
        return 1
    affinity = getattr(os, "sched_getaffinity", None)
    cpus = len(affinity(0)) if affinity is not None else (os.cpu_count() or 1)
    return max(1, min(cpus, episodes))


def run_workers(work: Work, todo: list[tuple[int, int]], workers: int, emit: Emit) -> None:
    """Run ``work(tasks, send)`` in ``workers`` forked processes over the episodes of ``todo``
    (each taken by exactly one worker); ``emit`` every outcome they send, in this process.

    Raises what a worker raised (a ``SymplanError`` keeps its message and exit code; anything
    else becomes a RuntimeError with the worker's traceback), or RuntimeError if a worker dies.
    """
    try:
        context = multiprocessing.get_context("fork")
    except ValueError:
        raise UsageError("--workers above 1 needs the 'fork' start method (Linux, macOS); "
                         "use --workers 1 here", "--workers") from None
    counter = context.Value("q", 0)
    results = context.Queue()
    parent = os.getpid()
    procs = [context.Process(target=_worker, args=(work, todo, counter, results, parent),
                             name=f"symplan-eval-{k}", daemon=True) for k in range(workers)]
    try:
        for p in procs:
            p.start()
        running = workers
        while running:
            try:
                message = results.get(timeout=POLL_S)
            except queue.Empty:
                dead = [p for p in procs if p.exitcode not in (None, 0)]
                if dead:
                    raise RuntimeError(f"evaluation worker {dead[0].name} died (exit code "
                                       f"{dead[0].exitcode})") from None
                if all(p.exitcode is not None for p in procs) and results.empty():
                    raise RuntimeError("evaluation workers exited before finishing") from None
                continue
            kind, payload = message
            if kind == "episode":
                emit(*payload)
            elif kind == "done":
                running -= 1
            else:
                raise _unpack_error(payload)
    finally:
        stop_children(procs)
        results.close()


def _worker(work: Work, todo: list[tuple[int, int]], counter, results, parent: int) -> None:
    guard_child(parent)
    import torch

    torch.set_num_threads(1)

    def tasks() -> Tasks:
        while os.getppid() == parent:
            with counter.get_lock():
                index = counter.value
                counter.value += 1
            if index >= len(todo):
                return
            yield todo[index]

    try:
        work(tasks(), lambda *outcome: results.put(("episode", outcome)))
        results.put(("done", None))
    except BaseException as err:  # noqa: BLE001 - reported to the parent, which re-raises
        results.put(("error", _pack_error(err)))
    finally:
        results.close()
        results.join_thread()


def _pack_error(err: BaseException) -> tuple[str, object]:
    if isinstance(err, SymplanError):
        return ("symplan", (str(err), int(err.exit_code)))
    return ("text", "".join(traceback.format_exception(err)))


def _unpack_error(payload: tuple[str, object]) -> BaseException:
    kind, value = payload
    if kind == "symplan":
        message, code = value
        err = SymplanError(message)
        err.exit_code = code
        return err
    return RuntimeError(f"evaluation worker failed:\n{value}")
