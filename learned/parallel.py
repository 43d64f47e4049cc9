"""Data-parallel training on one machine: N processes, one torch thread each, summing through
shared memory.

Why processes and not threads: the GPT-2 2x128 policy's matrices are small, so a second torch
thread inside one process mostly waits on the first; two processes that each take half of every
batch keep both cores busy on their own work and meet once per step.

Why not ``torch.distributed`` with gloo: it needs a TCP rendezvous and background threads, and
on this (loaded) machine its all-reduce over localhost of the policy's gradients (0.66 M floats)
took 4.7-5.2 ms (1.5-1.7 ms of CPU) and of four numbers 0.7-0.9 ms, against 3.8-4.0 ms (1.2-1.3
ms of CPU) and 0.26 ms here. Here every process writes its vector into its own row of a shared
tensor, waits at a barrier, and adds the rows up itself, in rank order. Every process therefore
computes the *same* sum, bit for bit, and, given the same gradients, takes the same optimiser
step: the weights stay identical across processes without ever being sent again.

Two buffers alternate, so one barrier per sum is enough: a process can only write a buffer again
after every process has passed the next barrier, that is, after all have read it.

``TrainingProcesses`` starts ranks 1..N-1 (rank 0 is the caller), and makes sure none of them
outlives the call: each child exits when the parent goes away, the parent breaks the barrier
when a child dies, and on the way out it joins them and kills any that linger. An error raised
in a child is re-raised in the parent.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import threading
import traceback
from collections.abc import Callable
from threading import BrokenBarrierError

import numpy as np
import torch

from learned.child_processes import guard_child, stop_children

RNG_BYTES = torch.get_rng_state().numel()  # the size of a CPU generator's state


def rank_seed(seed: int, rank: int) -> int:
    """The torch seed of rank ``rank``: rank 0 keeps the run's seed (a one-process run is
    unchanged), the others get independent dropout streams."""
    if rank == 0:
        return seed
    return int(np.random.SeedSequence([seed, rank]).generate_state(1, np.uint64)[0] >> 1)


class ShardGroup:
    """One rank's handle on the shared buffers and the barrier of ``procs`` processes."""

    def __init__(self, rank: int, procs: int, buffers: torch.Tensor,
                 barrier: multiprocessing.synchronize.Barrier) -> None:
        self.rank = rank
        self.procs = procs
        self.buffers = buffers  # [2, procs, capacity], in shared memory
        self.barrier = barrier
        self._calls = 0

    @property
    def capacity(self) -> int:
        return int(self.buffers.shape[2])

    def sum(self, vector: torch.Tensor) -> torch.Tensor:
        """The sum of every rank's ``vector`` (1-D float32), the same on every rank."""
        rows = self._exchange(vector)
        total = rows[0] + rows[1]  # in rank order, so every rank adds the same way
        for r in range(2, self.procs):
            total += rows[r]
        return total

    def gather(self, vector: torch.Tensor) -> torch.Tensor:
        """Every rank's ``vector`` (1-D float32, equal lengths), ``[procs, n]``."""
        return self._exchange(vector).clone()

    def _exchange(self, vector: torch.Tensor) -> torch.Tensor:
        n = vector.numel()
        if n > self.capacity:
            raise ValueError(f"vector of {n} values exceeds the shared buffer ({self.capacity})")
        buffer = self.buffers[self._calls % 2]
        self._calls += 1
        buffer[self.rank, :n].copy_(vector)
        self.barrier.wait()
        return buffer[:, :n]


RankMain = Callable[[ShardGroup], None]


def _child(rank: int, procs: int, buffers: torch.Tensor, barrier, errors, parent: int,
           main: RankMain) -> None:
    # Only rank 0 decides when to stop (a Ctrl-C reaches the whole process group): the
    # children carry on until it tells them, through the step's shared sum.
    guard_child(parent)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    torch.set_num_threads(1)
    try:
        main(ShardGroup(rank, procs, buffers, barrier))
    except BrokenBarrierError:
        os._exit(1)  # the parent gave up (its own error, or an interrupt): nothing to add
    except BaseException as err:  # noqa: BLE001 - reported to the parent, which re-raises
        try:
            errors.put((rank, err, traceback.format_exc()))
        except Exception:  # an exception that does not pickle: its text still goes
            errors.put((rank, None, traceback.format_exc()))
        barrier.abort()
        os._exit(1)


class TrainingProcesses:
    """``with TrainingProcesses(procs, capacity, main) as group:`` runs ``main(group_r)`` in new
    processes for ranks 1..procs-1 and hands the caller rank 0's ``group``.

    ``capacity`` is the longest vector summed. Processes are forked where the platform allows
    it (the policy, the data and the imports are then already there), else spawned.
    """

    def __init__(self, procs: int, capacity: int, main: RankMain) -> None:
        if procs < 2:
            raise ValueError("TrainingProcesses needs at least 2 processes")
        methods = multiprocessing.get_all_start_methods()
        self.context = multiprocessing.get_context("fork" if "fork" in methods else "spawn")
        self.procs = procs
        self.buffers = torch.zeros(2, procs, capacity).share_memory_()
        self.barrier = self.context.Barrier(procs)
        self.errors = self.context.SimpleQueue()
        self.main = main
        self.children: list = []
        self._done = threading.Event()
        self._watcher: threading.Thread | None = None

    def __enter__(self) -> ShardGroup:
        parent = os.getpid()
        for rank in range(1, self.procs):
            child = self.context.Process(
                target=_child, name=f"symplan-train-rank{rank}",
                args=(rank, self.procs, self.buffers, self.barrier, self.errors, parent,
                      self.main))
            child.start()
            self.children.append(child)
        self._watcher = threading.Thread(target=self._watch_children, daemon=True)
        self._watcher.start()
        return ShardGroup(0, self.procs, self.buffers, self.barrier)

    def _watch_children(self) -> None:
        # A child that dies (its error, or a kill) must not leave rank 0 waiting forever.
        while not self._done.wait(0.2):
            if any(c.exitcode not in (None, 0) for c in self.children):
                self.barrier.abort()
                return

    def __exit__(self, exc_type, exc, tb) -> None:
        self._done.set()
        if self._watcher is not None:
            self._watcher.join()  # one thread polls the children at a time
        if exc_type is not None:
            self.barrier.abort()
        # They stop through the barrier (done, or aborted): no SIGTERM, which they ignore.
        stop_children(self.children, 30 if exc_type is None else 5, terminate=False)
        failure = None
        while not self.errors.empty():
            failure = failure or self.errors.get()
        if failure is not None and (exc_type is None or issubclass(exc_type,
                                                                   BrokenBarrierError)):
            rank, err, text = failure
            if err is not None:
                raise err from RuntimeError(f"in training process {rank}:\n{text}")
            raise RuntimeError(f"training process {rank} failed:\n{text}")
        if exc_type is None and any(c.exitcode != 0 for c in self.children):
            codes = [c.exitcode for c in self.children]
            raise RuntimeError(f"a training process exited abnormally (exit codes {codes})")
