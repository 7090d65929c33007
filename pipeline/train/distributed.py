"""torchrun support: process group set-up, and the few collectives the loop needs (gloo CPU / nccl CUDA)."""

from __future__ import annotations

import os
from dataclasses import dataclass

import torch
import torch.distributed as dist

from pipeline.train.device import dist_backend


@dataclass(frozen=True)
class DistEnv:
    """Where this process sits in a torchrun launch; the defaults describe a plain single process."""

    rank: int = 0
    world_size: int = 1
    local_rank: int = 0
    owns_group: bool = False  # True when fit created the process group and must destroy it

    @property
    def enabled(self) -> bool:
        return self.world_size > 1

    @property
    def is_main(self) -> bool:
        return self.rank == 0


def init_distributed(device: torch.device) -> DistEnv:
    """Join the process group torchrun describes in the environment (WORLD_SIZE > 1), else do nothing."""
    world_size = int(os.environ.get("WORLD_SIZE", "1"))
    if world_size <= 1:
        return DistEnv()
    rank, local_rank = int(os.environ["RANK"]), int(os.environ.get("LOCAL_RANK", "0"))
    if device.type == "cuda":
        torch.cuda.set_device(local_rank)  # before the group forms, so nccl binds each rank to its own GPU
    owns = not dist.is_initialized()
    if owns:
        dist.init_process_group(dist_backend(device))
    return DistEnv(rank=rank, world_size=world_size, local_rank=local_rank, owns_group=owns)


def all_reduce_sum(values: list[float], device: torch.device) -> list[float]:
    """Sum a few float64 scalars over all ranks (one collective)."""
    t = torch.tensor(values, dtype=torch.float64, device=device)
    dist.all_reduce(t, op=dist.ReduceOp.SUM)
    return t.tolist()


def all_gather_text(text: str, world_size: int, device: torch.device) -> list[str]:
    """Gather one string from every rank, in rank order (bytes in uint8 tensors: no pickle)."""
    data = torch.tensor(list(text.encode()), dtype=torch.uint8, device=device)
    size = torch.tensor([data.numel()], dtype=torch.int64, device=device)
    sizes = [torch.zeros_like(size) for _ in range(world_size)]
    dist.all_gather(sizes, size)
    longest = int(max(s.item() for s in sizes))
    padded = torch.zeros(longest, dtype=torch.uint8, device=device)
    padded[: data.numel()] = data
    parts = [torch.zeros_like(padded) for _ in range(world_size)]
    dist.all_gather(parts, padded)
    return [bytes(p[: int(s.item())].cpu().tolist()).decode() for p, s in zip(parts, sizes, strict=True)]
