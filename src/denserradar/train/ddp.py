"""Distributed data parallel from ``torchrun`` environment variables (nanoGPT style).

Single process::

    denserradar train --config cfg.yaml --data DATA --gt GT --out RUN

Several processes on one machine (gloo on CPU, NCCL on GPUs), or several nodes::

    torchrun --standalone --nproc_per_node=2 -m denserradar train --config cfg.yaml --data DATA --gt GT --out RUN
    torchrun --nnodes=2 --node_rank=0 --master_addr=HOST --master_port=29500 --nproc_per_node=8 \
        -m denserradar train ...

Rank 0 builds the cache, logs, validates and saves; every rank trains on its DistributedSampler shard.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import torch


@dataclass(frozen=True)
class DistInfo:
    rank: int = 0
    world_size: int = 1
    local_rank: int = 0
    device: torch.device = torch.device("cpu")
    backend: str | None = None  # None = not distributed

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    @property
    def distributed(self) -> bool:
        return self.backend is not None


def check_device(preference: str) -> None:
    """A one-line ConfigError unless ``preference`` is ``auto``, ``cpu``, ``cuda`` or ``cuda:N`` (and CUDA is
    there when asked for)."""
    import re

    from denserradar.errors import ConfigError

    if not re.fullmatch(r"auto|cpu|cuda(:\d+)?", preference):
        raise ConfigError(f"--device must be auto, cpu, cuda or cuda:N, got {preference!r}")
    if preference.startswith("cuda") and not torch.cuda.is_available():
        raise ConfigError(f"--device {preference}: CUDA is not available here (use auto or cpu)")


def pick_device(preference: str = "auto", local_rank: int = 0) -> torch.device:
    """``auto`` = the local rank's GPU when CUDA is available, else CPU."""
    check_device(preference)
    if preference == "cpu" or (preference == "auto" and not torch.cuda.is_available()):
        return torch.device("cpu")
    if preference not in ("auto", "cuda"):
        return torch.device(preference)
    return torch.device("cuda", local_rank)


def init_distributed(device: str = "auto") -> DistInfo:
    """Join the process group described by torchrun's ``RANK``/``WORLD_SIZE``/``LOCAL_RANK`` (no-op when
    ``WORLD_SIZE`` is absent or 1)."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    local_rank = int(os.environ.get("LOCAL_RANK", "0"))
    dev = pick_device(device, local_rank)
    if world <= 1:
        return DistInfo(device=dev)
    import torch.distributed as dist

    backend = "nccl" if dev.type == "cuda" else "gloo"
    if dev.type == "cuda":
        torch.cuda.set_device(dev)
    if not dist.is_initialized():
        dist.init_process_group(backend=backend, init_method="env://")
    return DistInfo(rank=dist.get_rank(), world_size=dist.get_world_size(), local_rank=local_rank,
                    device=dev, backend=backend)


def barrier(info: DistInfo) -> None:
    if info.distributed:
        import torch.distributed as dist

        dist.barrier()


def ddp_wrapper(info: DistInfo):
    """A function wrapping a module in DDP for this process, or None when not distributed."""
    if not info.distributed:
        return None
    from torch.nn.parallel import DistributedDataParallel as DDP

    ids = [info.device.index] if info.device.type == "cuda" else None
    return lambda module: DDP(module, device_ids=ids)


def mean_over_ranks(values: dict[str, float], info: DistInfo) -> dict[str, float]:
    """Average logged floats over ranks (identity when not distributed)."""
    if not info.distributed or not values:
        return values
    import torch.distributed as dist

    names = sorted(values)
    t = torch.tensor([float(values[n]) for n in names], dtype=torch.float64,
                     device=info.device if info.backend == "nccl" else "cpu")
    dist.all_reduce(t)
    return {n: float(v) / info.world_size for n, v in zip(names, t.tolist())}


def cleanup(info: DistInfo) -> None:
    if info.distributed:
        import torch.distributed as dist

        if dist.is_initialized():
            dist.destroy_process_group()
