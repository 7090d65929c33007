"""Seeds and RNG state: every random stream of a run derives from the params seed (docs/design.md §7)."""

from __future__ import annotations

import json
import random

import numpy as np
import torch

BATCH_STREAM, GLOBAL_STREAM = 0, 1  # first word after the seed, so the two kinds of stream never collide


def derive_seed(*parts: int) -> int:
    """A 64-bit seed mixed from non-negative integers by numpy's SeedSequence (no ad-hoc arithmetic)."""
    return int(np.random.SeedSequence([int(p) for p in parts]).generate_state(1, np.uint64)[0])


def seed_everything(seed: int) -> None:
    """Seed python `random`, the numpy global RNG and torch (CPU and every CUDA device)."""
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


def step_generator(seed: int, step: int, rank: int = 0) -> torch.Generator:
    """The CPU generator that fit hands to batch_fn at `step` on `rank`: data is a pure function of these."""
    return torch.Generator().manual_seed(derive_seed(seed, BATCH_STREAM, step, rank))


def rng_state() -> str:
    """The global torch / CUDA / numpy / python RNG states of this process as one JSON string."""
    name, keys, pos, has_gauss, cached = np.random.get_state()
    version, internal, gauss_next = random.getstate()
    cuda = [s.tolist() for s in torch.cuda.get_rng_state_all()] if torch.cuda.is_initialized() else []
    return json.dumps({
        "torch": torch.get_rng_state().tolist(), "cuda": cuda,
        "numpy": [name, keys.tolist(), int(pos), int(has_gauss), float(cached)],
        "python": [version, list(internal), gauss_next],
    })


def set_rng_state(state: str) -> None:
    """Restore the states written by rng_state()."""
    s = json.loads(state)
    torch.set_rng_state(torch.tensor(s["torch"], dtype=torch.uint8))
    if s["cuda"] and torch.cuda.is_available():
        torch.cuda.set_rng_state_all([torch.tensor(c, dtype=torch.uint8) for c in s["cuda"]])
    name, keys, pos, has_gauss, cached = s["numpy"]
    np.random.set_state((name, np.array(keys, dtype=np.uint32), pos, has_gauss, cached))
    version, internal, gauss_next = s["python"]
    random.setstate((version, tuple(internal), gauss_next))
