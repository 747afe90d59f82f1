"""One PPO training split over processes on this machine (data parallel).

A `TrainingGroup` is P processes training one agent. Each steps its own share of the
platforms and keeps its own rollout; every minibatch's gradient is averaged over the
processes before the optimizer step (`average_gradients`), so all of them hold the same
weights at every step: the update of one process whose minibatch is the P minibatches
together (each process normalizes the advantages of its own part). Rank 0, the process that
called `start`, evaluates, reports and saves. At every rollout's end it sends the others
its observation and return normalization (`share_normalization`) and whether to stop
(`broadcast_flag`), so every process runs the same number of rollouts.

The processes hand data over in shared memory: memory-mapped files in a temporary
directory, one slot per process, and per-process counters of the hand-overs each has
arrived at and finished. A waiting process spins for a moment, then polls: a blocking
primitive (a socket, a semaphore) would cost a scheduler wake-up at every minibatch.
Nothing leaves the machine. A process that ends early ends the training: rank 0, which
waits on every process, raises naming it and its exit code and ends the others; a process
whose rank 0 has ended raises too. `check_same_weights` at the end of a training proves
that the processes stayed in step.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import shutil
import tempfile
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

SPIN_S = 0.002  # a wait spins this long before it polls
POLL_S = 1e-4  # then sleeps this long between looks
LIVENESS_S = 0.5  # and checks this often that the processes it waits for live


@dataclass(frozen=True)
class Rendezvous:
    """What a spawned process needs to join its group: the shared directory, the group's
    size, its rank and a lock used only as a memory barrier around every hand-over."""

    directory: str
    size: int
    rank: int
    fence: Any


class TrainingGroup:
    """This process's place (``rank`` of ``size``) in a training; see the module docstring.

    A group of one (`alone`) is a plain single-process training: every method is then the
    identity."""

    def __init__(self, rendezvous: Rendezvous | None, processes: tuple = ()):
        self.rank = 0 if rendezvous is None else rendezvous.rank
        self.size = 1 if rendezvous is None else rendezvous.size
        if rendezvous is None:
            return
        self._rendezvous, self._processes = rendezvous, processes
        self._handovers = 0
        counters = Path(rendezvous.directory) / "counters"
        self._arrived, self._done = np.memmap(counters, np.int64, "r+", shape=(2, self.size))
        self._blocks: dict[str, np.ndarray] = {}

    @classmethod
    def alone(cls) -> TrainingGroup:
        return cls(None)

    @classmethod
    @contextlib.contextmanager
    def start(
        cls, size: int, follower: Callable[..., None], args: tuple[Any, ...]
    ) -> Iterator[TrainingGroup]:
        """Rank 0 of `size` here; ranks 1.. run ``follower(*args, rendezvous)`` in spawned
        processes, which must `join` with it. On leaving, the other processes have ended;
        RuntimeError (one line) if one of them ended early or failed."""
        if size == 1:
            yield cls.alone()
            return
        directory = tempfile.mkdtemp(prefix="ff-gym-training-")
        np.memmap(Path(directory) / "counters", np.int64, "w+", shape=(2, size)).flush()
        context = multiprocessing.get_context("spawn")  # a fork would copy torch's state
        fence = context.Lock()
        processes = tuple(
            context.Process(
                target=follower,
                args=(*args, Rendezvous(directory, size, rank, fence)),
                daemon=True,
            )
            for rank in range(1, size)
        )
        try:
            for process in processes:
                process.start()
            group = cls(Rendezvous(directory, size, 0, fence), processes)
            group.broadcast_flag(True)  # returns once every process has joined
            yield group
            for process in processes:
                process.join()
            ended = [
                f"process {rank} ended with code {process.exitcode}"
                for rank, process in enumerate(processes, 1)
                if process.exitcode
            ]
            if ended:
                raise RuntimeError(f"training {', '.join(ended)}")
        finally:
            for process in processes:
                if process.is_alive():
                    process.terminate()
                    process.join()
            shutil.rmtree(directory, ignore_errors=True)

    @classmethod
    def join(cls, rendezvous: Rendezvous) -> TrainingGroup:
        """A spawned process's entry into the group `start` made."""
        group = cls(rendezvous)
        group.broadcast_flag(True)
        return group

    def average_gradients(self, module: Any) -> None:
        """Give every process rank 0's parameters of `module` (a torch module), then average
        each backward pass's gradients over the group once all of them have arrived."""
        if self.size == 1:
            return
        import torch  # the rl extra: a group of one (no torch needed) never gets here

        parameters = _trained(module)
        with torch.no_grad():
            flat = self._broadcast("parameters", _flatten(parameters))
            _unflatten(torch.from_numpy(flat), parameters)
        pending = [len(parameters)]

        def arrived(_: Any) -> None:
            pending[0] -= 1
            if pending[0]:
                return
            pending[0] = len(parameters)
            gradients = [parameter.grad for parameter in parameters]
            flat = _flatten(gradients)
            _unflatten(torch.from_numpy(self._average("gradients", flat)), gradients)

        for parameter in parameters:
            parameter.register_post_accumulate_grad_hook(arrived)

    def check_same_weights(self, module: Any) -> None:
        """RuntimeError in every process unless all hold rank 0's parameters of `module`."""
        if self.size == 1:
            return
        flat = _flatten(_trained(module))
        differs = not np.array_equal(self._broadcast("parameters", flat), flat)
        if self._average("flag", np.array([float(differs)]))[0] > 0:
            raise RuntimeError("the training processes' weights diverged")

    def share_normalization(self, normalization: Any) -> None:
        """Overwrite the others' running statistics in `normalization` (an SB3
        `VecNormalize`: ``obs_rms``, ``ret_rms``) with rank 0's."""
        if self.size == 1:
            return
        statistics = [normalization.obs_rms, normalization.ret_rms]
        packed = [np.r_[rms.mean.ravel(), rms.var.ravel(), rms.count] for rms in statistics]
        values = self._broadcast("normalization", np.concatenate(packed))
        offset = 0
        for rms in statistics:
            size = rms.mean.size
            rms.mean = values[offset : offset + size].reshape(rms.mean.shape).copy()
            rms.var = values[offset + size : offset + 2 * size].reshape(rms.var.shape).copy()
            rms.count = float(values[offset + 2 * size])
            offset += 2 * size + 1

    def broadcast_flag(self, flag: bool) -> bool:
        """Rank 0's `flag`, in every process."""
        if self.size == 1:
            return flag
        return bool(self._broadcast("flag", np.array([float(flag)]))[0])

    def _broadcast(self, name: str, values: np.ndarray) -> np.ndarray:
        """Rank 0's `values` (the same shape and dtype in every process)."""
        return self._handover(name, values, self.rank == 0, lambda slots: slots[0].copy())

    def _average(self, name: str, values: np.ndarray) -> np.ndarray:
        """The mean of every process's `values`, summed in rank order (the same bits in
        every process)."""

        def mean(slots: np.ndarray) -> np.ndarray:
            total = slots[0].copy()
            for slot in slots[1:]:
                total += slot
            return total / self.size

        return self._handover(name, values, True, mean)

    def _handover(
        self,
        name: str,
        values: np.ndarray,
        writes: bool,
        read: Callable[[np.ndarray], np.ndarray],
    ) -> np.ndarray:
        """Once everyone has read the last hand-over, put `values` in this process's slot
        of block `name` (if `writes`); once everyone has, return ``read(slots)``."""
        block = self._block(name, values)
        self._wait(self._done, self._handovers)
        self._handovers += 1
        if writes:
            block[self.rank] = values
        with self._fence():  # the slot is written before the counter says so
            self._arrived[self.rank] = self._handovers
        self._wait(self._arrived, self._handovers)
        with self._fence():  # and read after every counter said so, before this one says so
            result = read(block)
            self._done[self.rank] = self._handovers
        return result

    @contextlib.contextmanager
    def _fence(self) -> Iterator[None]:
        """The group's lock held, as a memory barrier; a process that ended holding it is
        reported, not waited for."""
        lock = self._rendezvous.fence
        while not lock.acquire(timeout=LIVENESS_S):
            self._check_alive()
        try:
            yield
        finally:
            lock.release()

    def _block(self, name: str, values: np.ndarray) -> np.ndarray:
        """The shared (size, *values.shape) block `name`, made by whoever comes first."""
        block = self._blocks.get(name)
        if block is None:
            path = Path(self._rendezvous.directory) / name
            shape = (self.size, *values.shape)
            with path.open("a+b") as handle:  # every process asks for the same size
                handle.truncate(int(np.prod(shape)) * values.dtype.itemsize)
            block = self._blocks[name] = np.memmap(path, values.dtype, "r+", shape=shape)
        return block

    def _wait(self, counters: np.ndarray, handover: int) -> None:
        """Until every process's `counters` entry is at least `handover`."""
        spin_until = time.perf_counter() + SPIN_S
        check_at = time.perf_counter() + LIVENESS_S
        while (counters < handover).any():
            now = time.perf_counter()
            if now < spin_until:
                continue
            time.sleep(POLL_S)
            if now >= check_at and (counters < handover).any():  # (one that arrived and ended
                check_at = now + LIVENESS_S  # in the sleep is not an early end)
                self._check_alive()

    def _check_alive(self) -> None:
        for rank, process in enumerate(self._processes, 1):
            if process.exitcode is not None:
                raise RuntimeError(f"training process {rank} ended with code {process.exitcode}")
        parent = multiprocessing.parent_process()
        if self.rank and parent is not None and not parent.is_alive():
            raise RuntimeError("the training's rank 0 ended")


def _trained(module: Any) -> list[Any]:
    """The parameters of `module` (a torch module) that training changes, in order."""
    return [parameter for parameter in module.parameters() if parameter.requires_grad]


def _flatten(tensors: list[Any]) -> np.ndarray:
    """`tensors` concatenated into one flat array (a copy)."""
    import torch  # the rl extra

    return torch.cat([tensor.detach().reshape(-1) for tensor in tensors]).numpy()


def _unflatten(flat: Any, tensors: list[Any]) -> None:
    """Copy the concatenation `flat` back into `tensors`, in order."""
    offset = 0
    for tensor in tensors:
        tensor.copy_(flat[offset : offset + tensor.numel()].view_as(tensor))
        offset += tensor.numel()
