"""fit(): the one training loop every stage reuses (docs/design.md §7 "Training").

Data is a pure function of the step, batch_fn(step, generator(seed, step, rank)), and everything else a
step depends on (weights, optimiser, schedule, EMA, RNG states, loss history) is in the checkpoint, so a
resumed run continues the uninterrupted run's loss curve exactly.
"""

from __future__ import annotations

import math
import signal
import threading
import time
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
import torch.distributed as dist
from torch import nn
from torch.nn.parallel import DistributedDataParallel
from torch.utils.data import DataLoader, Dataset
from tqdm import tqdm

from pipeline.errors import LangvideoError
from pipeline.train.checkpoint import load_checkpoint, run_hash, save_checkpoint
from pipeline.train.device import autocast, resolve_bf16, resolve_device
from pipeline.train.distributed import DistEnv, all_gather_text, all_reduce_sum, init_distributed
from pipeline.train.ema import ema_update, make_ema
from pipeline.train.live import log_step, open_live
from pipeline.train.optim import clip_gradients, make_optimizer, make_scheduler
from pipeline.train.params import TrainConfig
from pipeline.train.seeding import (
    GLOBAL_STREAM,
    derive_seed,
    rng_state,
    seed_everything,
    set_rng_state,
    step_generator,
)

BatchFn = Callable[[int, torch.Generator], Any]
LossFn = Callable[[nn.Module, Any], dict[str, torch.Tensor]]
AfterStep = Callable[[nn.Module, dict[str, torch.Tensor]], None]


@dataclass
class TrainResult:
    model: nn.Module            # the trained model, unwrapped from DistributedDataParallel
    ema: nn.Module | None       # the EMA copy, None when cfg.ema_decay = 0
    losses: list[float]         # rank 0's loss at every step from step 0, including steps before a resume
    steps: int                  # optimiser steps done in total (= cfg.steps)
    seconds: float              # wall time of this call (a resumed call counts only its own part)
    resumed_from: int | None    # the checkpoint step this call started from, None for a fresh start


class _StepBatches(Dataset):
    """Item `step` is batch_fn(step, generator seeded from (seed, step, rank))."""

    def __init__(self, batch_fn: BatchFn, seed: int, rank: int) -> None:
        self.batch_fn, self.seed, self.rank = batch_fn, seed, rank

    def __getitem__(self, step: int) -> Any:
        return self.batch_fn(step, step_generator(self.seed, step, self.rank))


def _keep(batch: Any) -> Any:
    return batch  # no collation: loss_fn gets the batch exactly as batch_fn built it


def _worker_init(_: int) -> None:
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # workers must not inherit the loop's SIGTERM handler


def _batches(batch_fn: BatchFn, seed: int, rank: int, start: int, cfg: TrainConfig,
             device: torch.device) -> Iterator[tuple[int, Any]]:
    """(step, batch) for steps start..cfg.steps-1; cfg.num_workers > 0 prefetches them in worker processes."""
    if start >= cfg.steps:
        return
    # the loader gets its own generator, so that it leaves the global RNG (dropout) alone
    loader = DataLoader(_StepBatches(batch_fn, seed, rank), batch_size=None, sampler=range(start, cfg.steps),
                        num_workers=cfg.num_workers, collate_fn=_keep, pin_memory=device.type == "cuda",
                        worker_init_fn=_worker_init, generator=torch.Generator().manual_seed(seed))
    yield from enumerate(loader, start)


def to_device(batch: Any, device: torch.device) -> Any:
    """Move every tensor in a (nested) dict / list / tuple / namedtuple to `device`."""
    if isinstance(batch, torch.Tensor):
        return batch.to(device, non_blocking=True)
    if isinstance(batch, Mapping):
        return {k: to_device(v, device) for k, v in batch.items()}
    if isinstance(batch, tuple) and hasattr(batch, "_fields"):
        return type(batch)(*(to_device(v, device) for v in batch))
    if isinstance(batch, list | tuple):
        return type(batch)(to_device(v, device) for v in batch)
    return batch


class _SigtermFlag:
    """While active, SIGTERM only sets `requested`; the loop then finishes its step, saves and exits 143."""

    def __init__(self) -> None:
        self.requested = False
        self._previous: Any = None
        self._installed = False

    def _handle(self, signum: int, frame: Any) -> None:
        self.requested = True

    def __enter__(self) -> _SigtermFlag:
        if threading.current_thread() is threading.main_thread():  # signal handlers live in the main thread
            self._previous = signal.signal(signal.SIGTERM, self._handle)
            self._installed = True
        return self

    def __exit__(self, *exc: Any) -> None:
        if self._installed:
            signal.signal(signal.SIGTERM, self._previous)


def _train_step(net: nn.Module, model: nn.Module, ema: nn.Module | None, batch: Any, loss_fn: LossFn,
                optimizer: torch.optim.Optimizer, scheduler: torch.optim.lr_scheduler.LRScheduler,
                cfg: TrainConfig, device: torch.device, after_step: AfterStep | None = None) -> dict[str, float]:
    """Forward (optionally under bf16 autocast), backward, clip, AdamW step, schedule step, EMA update."""
    with autocast(device, cfg.bf16):
        out = loss_fn(net, batch)
    if not isinstance(out, Mapping) or "loss" not in out:
        got = list(out) if isinstance(out, Mapping) else type(out).__name__
        raise LangvideoError(f"loss_fn must return a dict with a 'loss' entry; got {got}")
    optimizer.zero_grad(set_to_none=True)
    out["loss"].backward()
    grad_norm = clip_gradients((p for g in optimizer.param_groups for p in g["params"]), cfg.grad_clip)
    lr = optimizer.param_groups[0]["lr"]  # the rate this step used
    optimizer.step()
    scheduler.step()
    if ema is not None:
        ema_update(ema, model, cfg.ema_decay)
    if after_step is not None:  # e.g. a momentum teacher inside the model (LSS, SVT), before any checkpoint
        after_step(model, out)
    metrics = {k: float(v.detach()) if isinstance(v, torch.Tensor) else float(v) for k, v in out.items()}
    return {**metrics, "lr": lr, "grad_norm": grad_norm}


def fit(model: nn.Module, batch_fn: BatchFn, loss_fn: LossFn, cfg: TrainConfig, *, seed: int,
        ckpt_dir: Path, live_dir: Path | None = None, desc: str = "train",
        fingerprint: Any = None, device: str | torch.device = "auto",
        after_step: AfterStep | None = None) -> TrainResult:
    """Train `model` for cfg.steps AdamW steps on `device` and return it, resuming from ckpt_dir when it holds
    a checkpoint of the same run (same code, params, data and shapes: checkpoint.run_hash).

    batch_fn(step, g) builds the batch of `step` from the CPU generator g (seeded from seed, step, rank);
    fit moves its tensors to the device. loss_fn(model, batch) returns {"loss": scalar, ...other
    scalar metrics}; it must call model(...) (under torchrun that is the DDP wrapper, whose forward
    synchronises gradients). `fingerprint` (JSON-able, optional) joins the checkpoint hash: pass what
    else defines the run (the stage's own params, a digest of its data), so a changed stage never resumes
    a stale checkpoint. `device`: the `device` param (auto: CUDA when present; under torchrun each rank
    takes cuda:LOCAL_RANK, with nccl; gloo on CPU).
    cfg.batch_size is for batch_fn to read (fit never builds batches itself); cfg.num_workers > 0 runs
    batch_fn in forked DataLoader workers, with the same batches as in-process.
    after_step(model, loss_fn's dict), when given, runs after every optimiser step (the unwrapped model), so
    state it updates is in the next checkpoint. SIGTERM: the current step finishes, a checkpoint is written,
    SystemExit(143) is raised.
    """
    device = resolve_device(device)
    cfg = cfg.model_copy(update={"bf16": resolve_bf16(cfg.bf16, device)})  # auto: as this device runs it
    env = init_distributed(device)
    model.to(device)
    try:
        return _fit(model, batch_fn, loss_fn, cfg, seed, Path(ckpt_dir), live_dir, desc, fingerprint, env,
                    device, after_step)
    finally:
        if env.owns_group:
            dist.destroy_process_group()


def _fit(model: nn.Module, batch_fn: BatchFn, loss_fn: LossFn, cfg: TrainConfig, seed: int, ckpt_dir: Path,
         live_dir: Path | None, desc: str, fingerprint: Any, env: DistEnv,
         device: torch.device, after_step: AfterStep | None) -> TrainResult:
    t0 = time.perf_counter()
    run_id = run_hash(cfg, seed, model, env.world_size, fingerprint)
    net: nn.Module = model
    if env.enabled:  # DDP broadcasts rank 0's weights, so every rank starts (and stays) identical
        net = DistributedDataParallel(model, device_ids=[device.index] if device.type == "cuda" else None)
    ema = make_ema(model) if cfg.ema_decay > 0 else None
    optimizer = make_optimizer(model, cfg)
    scheduler = make_scheduler(optimizer, cfg)
    model.train()

    state = load_checkpoint(ckpt_dir, run_id, model, ema, verbose=env.is_main)
    if state is None:
        start, losses, logged = 0, [], []
        seed_everything(derive_seed(seed, GLOBAL_STREAM, env.rank))  # dropout etc.: one stream per rank
    else:
        start, losses, logged = state["step"], state["losses"], state["log"]
        optimizer.load_state_dict(state["optimizer"])
        scheduler.load_state_dict(state["scheduler"])
        set_rng_state(state["rng"][env.rank])

    def save(step: int) -> None:
        rngs = all_gather_text(rng_state(), env.world_size, device) if env.enabled else [rng_state()]
        if env.is_main:
            save_checkpoint(ckpt_dir, run_id=run_id, step=step, model=model, ema=ema, optimizer=optimizer,
                            scheduler=scheduler, losses=losses, log=logged, rng=rngs)

    live = open_live(Path(live_dir), logged) if env.is_main and live_dir is not None else None
    bar = tqdm(total=cfg.steps, initial=start, desc=desc, disable=not env.is_main, dynamic_ncols=True)
    try:
        with _SigtermFlag() as sigterm:
            for step, batch in _batches(batch_fn, seed, env.rank, start, cfg, device):
                batch = to_device(batch, device)
                metrics = _train_step(net, model, ema, batch, loss_fn, optimizer, scheduler, cfg, device,
                                      after_step)
                loss, stop, bad = metrics["loss"], sigterm.requested, not math.isfinite(metrics["loss"])
                if env.enabled:  # one collective: rank 0's loss; was any rank signalled, did any diverge
                    loss, n_stop, n_bad = all_reduce_sum(
                        [loss if env.is_main else 0.0, float(stop), float(bad)], device)
                    stop, bad = n_stop > 0, n_bad > 0
                if bad:
                    raise LangvideoError(f"{desc}: loss is not finite at step {step}; lower train.lr, "
                                         "tighten train.grad_clip or turn off train.bf16")
                losses.append(loss)
                bar.set_postfix(loss=f"{loss:.4g}", refresh=False)
                bar.update(1)
                if step % cfg.log_every == 0 or step == cfg.steps - 1:  # kept in the checkpoint, live or not
                    logged.append((step, {**metrics, "loss": loss}))
                    if live is not None:
                        log_step(live, *logged[-1])
                done = step + 1
                if done % cfg.checkpoint_every == 0 or done == cfg.steps or stop:
                    save(done)
                if stop:
                    if env.is_main:
                        print(f"{desc}: SIGTERM, stopped after step {done}/{cfg.steps}; "
                              f"checkpoint in {ckpt_dir}", flush=True)
                    raise SystemExit(143)
    finally:
        bar.close()
        if live is not None:
            live.end()
    if env.enabled:
        dist.barrier()
    seconds = time.perf_counter() - t0
    resumed_from = None if state is None else start
    if env.is_main:
        ran = cfg.steps - start
        where = "" if resumed_from is None else f", resumed from step {resumed_from}"
        print(f"{desc}: {cfg.steps} steps ({ran} in this run{where}) in {seconds:.1f}s, "
              f"loss {losses[0]:.4g} -> {losses[-1]:.4g}", flush=True)
    return TrainResult(model=model, ema=ema, losses=losses, steps=cfg.steps, seconds=seconds,
                       resumed_from=resumed_from)
