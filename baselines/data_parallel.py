"""One PPO training split over processes on this machine (data parallel).

A `TrainingGroup` is P processes training one agent. Each steps its own share of the
platforms and keeps its own rollout; every minibatch's gradient is averaged over the
processes before the optimizer step (`average_gradients`), so all of them hold the same
weights at every step: the update of one process whose minibatch is the P minibatches
together (each process normalizes the advantages of its own part). Rank 0, the process that
called `start`, evaluates, reports and saves. At every rollout's end it sends the others
its observation and return normalization (`share_normalization`) and whether to stop
(`broadcast_flag`), so every process runs the same number of rollouts.

The processes talk through torch.distributed's gloo backend bound to the loopback
interface, with a file store in a temporary directory as the rendezvous: no port is
chosen and nothing leaves the machine. A process that ends early takes the others down:
its peers' next collective fails, and rank 0 says which process ended and with what code.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import shutil
import socket
import tempfile
from collections.abc import Callable, Iterator
from datetime import timedelta
from typing import Any

import numpy as np

JOIN_POLL_S = 0.5  # how often rank 0 checks, while waiting for the others, that they live
COLLECTIVE_TIMEOUT = timedelta(minutes=30)  # rank 0's evaluations run while the rest wait


class TrainingGroup:
    """This process's place (``rank`` of ``size``) in a training; see the module docstring.

    A group of one (`alone`) is a plain single-process training: every method is then the
    identity."""

    def __init__(self, rank: int, size: int):
        self.rank, self.size = rank, size

    @classmethod
    def alone(cls) -> TrainingGroup:
        return cls(0, 1)

    @classmethod
    @contextlib.contextmanager
    def start(
        cls, size: int, follower: Callable[..., None], args: tuple[Any, ...]
    ) -> Iterator[TrainingGroup]:
        """Rank 0 of `size` here; ranks 1.. run ``follower(*args, rank, size, store_path)``
        in spawned processes, which must call `join`. On leaving, the group is closed and
        the other processes have ended; RuntimeError (one line) if one of them ended early."""
        if size == 1:
            yield cls.alone()
            return
        directory = tempfile.mkdtemp(prefix="ff-gym-training-")
        store_path = os.path.join(directory, "store")
        context = multiprocessing.get_context("spawn")  # a fork would copy torch's state
        processes = [
            context.Process(target=follower, args=(*args, rank, size, store_path), daemon=True)
            for rank in range(1, size)
        ]
        try:
            for process in processes:
                process.start()
            group = cls._join(0, size, store_path, processes)
            try:
                yield group
            except RuntimeError as error:
                ended = [
                    f"process {rank} ended with code {process.exitcode}"
                    for rank, process in enumerate(processes, 1)
                    if process.exitcode not in (None, 0)
                ]
                if ended:
                    raise RuntimeError(f"training failed: {', '.join(ended)}") from error
                raise
            finally:
                _leave()
            for process in processes:
                process.join()
        finally:
            for process in processes:
                if process.is_alive():
                    process.terminate()
                    process.join()
            shutil.rmtree(directory, ignore_errors=True)

    @classmethod
    def join(cls, rank: int, size: int, store_path: str) -> TrainingGroup:
        """A follower's entry: this process as `rank` of the group started at `store_path`;
        call `close` when done."""
        return cls._join(rank, size, store_path, ())

    @classmethod
    def _join(cls, rank: int, size: int, store_path: str, others: tuple | list) -> TrainingGroup:
        import torch.distributed as dist

        store = dist.FileStore(store_path, size)
        store.set(f"joined/{rank}", "1")
        keys = [f"joined/{other}" for other in range(size)]
        while True:  # rank 0 watches the processes it started while they come up
            try:
                store.wait(keys, timedelta(seconds=JOIN_POLL_S))
                break
            except RuntimeError:  # the wait timed out
                ended = [process.exitcode for process in others if process.exitcode is not None]
                if ended:
                    raise RuntimeError(
                        f"a training process ended (code {ended[0]}) before joining"
                    ) from None
        with _gloo_on_loopback():
            dist.init_process_group(
                "gloo", store=store, rank=rank, world_size=size, timeout=COLLECTIVE_TIMEOUT
            )
        return cls(rank, size)

    def close(self) -> None:
        if self.size > 1:
            _leave()

    def average_gradients(self, module: Any) -> None:
        """Give every process rank 0's parameters of `module` (a torch module), then average
        each backward pass's gradients over the group once all of them have arrived."""
        if self.size == 1:
            return
        import torch
        import torch.distributed as dist

        parameters = [parameter for parameter in module.parameters() if parameter.requires_grad]
        with torch.no_grad():
            for parameter in parameters:
                dist.broadcast(parameter, 0)
        pending = [len(parameters)]

        def arrived(_: Any) -> None:
            pending[0] -= 1
            if pending[0]:
                return
            pending[0] = len(parameters)
            gradients = [parameter.grad for parameter in parameters]
            flat = torch.cat([gradient.reshape(-1) for gradient in gradients])
            dist.all_reduce(flat)
            flat /= self.size
            offset = 0
            for gradient in gradients:
                gradient.copy_(flat[offset : offset + gradient.numel()].view_as(gradient))
                offset += gradient.numel()

        for parameter in parameters:
            parameter.register_post_accumulate_grad_hook(arrived)

    def share_normalization(self, normalization: Any) -> None:
        """Overwrite the others' running statistics in `normalization` (an SB3
        `VecNormalize`: ``obs_rms``, ``ret_rms``) with rank 0's."""
        if self.size == 1:
            return
        import torch
        import torch.distributed as dist

        statistics = [normalization.obs_rms, normalization.ret_rms]
        packed = [np.r_[rms.mean.ravel(), rms.var.ravel(), rms.count] for rms in statistics]
        flat = torch.from_numpy(np.concatenate(packed))
        dist.broadcast(flat, 0)
        values = flat.numpy()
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
        import torch
        import torch.distributed as dist

        value = torch.tensor([float(flag)])
        dist.broadcast(value, 0)
        return bool(value.item())


def _leave() -> None:
    import torch.distributed as dist

    if dist.is_initialized():
        dist.destroy_process_group()


@contextlib.contextmanager
def _gloo_on_loopback() -> Iterator[None]:
    """Gloo binds to the interface ``GLOO_SOCKET_IFNAME`` names: here the loopback one,
    whatever the environment says, restored afterwards."""
    name = "GLOO_SOCKET_IFNAME"
    before = os.environ.get(name)
    os.environ[name] = next(
        interface for _, interface in socket.if_nameindex() if interface.startswith("lo")
    )
    try:
        yield
    finally:
        if before is None:
            os.environ.pop(name)
        else:
            os.environ[name] = before
