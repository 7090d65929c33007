"""The demo videos with their flows and actions, and the batches of System 2, System 1 and BC-Scratch
(§6.2.2, §6.5.2, §6.5.4). Flow rows of data/flow/<episode>.npy: [:, 0] = x_i → x_{i+k}, [:, 1] = x_i → x_{i−k}
(the previous motion on the current frame's pixels, §6.5.2; zeros for i < k)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from pipeline.errors import ArtifactError
from pipeline.io import load_npy, read_table
from pipeline.langtomo.modeling_policy import flow_tensor, frame_tensor, ltm_s_input
from pipeline.langtomo.modeling_system2 import System2
from pipeline.langtomo.params import PolicyTrainConfig, System2Config

BatchFn = Callable[[int, torch.Generator], dict[str, torch.Tensor]]


@dataclass
class DemoVideos:
    """Episodes of some splits, all in memory: frames (N+1, H, W, 3) uint8, flows (N+1−k, 2, H, W, 2) float16,
    actions (N, 4) float32, and the instruction embedding of each."""

    episodes: list[dict[str, Any]]
    rgb: list[np.ndarray]
    flow: list[np.ndarray]
    actions: list[np.ndarray]
    text: np.ndarray  # (E, D) float32
    k: int

    @classmethod
    def load(cls, demos_dir: Path, flow_dir: Path, splits: Sequence[str], encode: Callable[[list[str]], np.ndarray],
             tasks: Sequence[str] | None = None, cameras: Sequence[str] | None = None,
             per_task: int = 0) -> DemoVideos:
        """Episodes of `splits` (optionally only `tasks` × `cameras`, the first `per_task` seeds of each task and
        camera), in episodes.parquet order."""
        demos_dir, flow_dir = Path(demos_dir), Path(flow_dir)
        rows = [e for e in read_table(demos_dir / "episodes.parquet", "episodes").to_pylist()
                if e["split"] in splits and (tasks is None or e["task"] in tasks)
                and (cameras is None or e["camera"] in cameras)]
        if per_task:
            count: dict[tuple[str, str], int] = {}
            keep = []
            for e in sorted(rows, key=lambda e: (e["task"], e["camera"], e["seed"])):
                key = (e["task"], e["camera"])
                if count.get(key, 0) < per_task:
                    count[key] = count.get(key, 0) + 1
                    keep.append(e["episode_id"])
            rows = [e for e in rows if e["episode_id"] in set(keep)]
        if not rows:
            raise ArtifactError(f"{demos_dir}/episodes.parquet: no {'/'.join(splits)} episodes"
                                + (f" of tasks {list(tasks)}" if tasks else "") + "; rerun the demos stage with "
                                "those tasks, cameras and seeds")
        steps = read_table(demos_dir / "steps.parquet", "steps").to_pydict()
        by_episode: dict[str, list[Any]] = {}
        for eid, action in zip(steps["episode_id"], steps["action"], strict=True):
            by_episode.setdefault(eid, []).append(action)
        rgb, flow, actions, k = [], [], [], -1
        for e in rows:
            frames = load_npy(demos_dir / "episodes" / e["episode_id"] / "rgb.npy", np.uint8, 4, mmap=False)
            f = load_npy(flow_dir / f"{e['episode_id']}.npy", np.float16, 5, mmap=False)
            k_e = len(frames) - len(f)
            if f.shape[1:] != (2, *frames.shape[1:3], 2) or k_e < 1 or (k >= 0 and k_e != k):
                raise ArtifactError(f"{flow_dir}/{e['episode_id']}.npy: flow {f.shape} does not fit frames "
                                    f"{frames.shape} at one offset for every episode; rerun the flow stage")
            k = k_e
            rgb.append(frames)
            flow.append(f)
            actions.append(np.asarray(by_episode[e["episode_id"]], np.float32))
        text = encode([e["instruction"] for e in rows]).astype(np.float32)
        return cls(rows, rgb, flow, actions, text, k)

    def __len__(self) -> int:
        return len(self.episodes)


# --- System 2 ----------------------------------------------------------------------------------------------------

def motion_samples(videos: DemoVideos, cfg: System2Config) -> list[tuple[int, int]]:
    """(episode, frame) pairs: frames with forward flow and some motion (no-motion pairs dropped), and the last
    cfg.end_frames frames of each video, whose target is zero motion (§6.5.4)."""
    out = []
    for e, (frames, flow) in enumerate(zip(videos.rgb, videos.flow, strict=True)):
        moving = np.abs(flow[:, 0].astype(np.float32)).max(axis=(1, 2, 3)) >= cfg.min_motion_px
        out += [(e, int(i)) for i in np.flatnonzero(moving)]
        out += [(e, i) for i in range(max(len(frames) - cfg.end_frames, len(flow)), len(frames))]
    if not out:
        raise ArtifactError("langtomo: no frame pair has motion above system2.min_motion_px; lower it or check the "
                            "demo flows")
    return out


def _crop(g: torch.Generator, size: int, scale: tuple[float, float]) -> tuple[int, int, int]:
    """(top, left, side) of a random square crop with side ∈ scale × size."""
    lo, hi = scale
    side = max(2, round(size * (lo + (hi - lo) * float(torch.rand((), generator=g)))))
    top = int(torch.randint(0, size - side + 1, (), generator=g))
    left = int(torch.randint(0, size - side + 1, (), generator=g))
    return top, left, side


def _resize(x: torch.Tensor, res: int) -> torch.Tensor:
    return F.interpolate(x[None], size=(res, res), mode="bilinear", align_corners=False)[0]


def system2_batch_fn(videos: DemoVideos, samples: list[tuple[int, int]], model: System2, cfg: System2Config,
                     batch_size: int) -> BatchFn:
    """Random pairs with a flow-consistent crop + resize to the UNet's side (§6.5.4), the previous flow corrupted
    with probability cfg.prev_corrupt (first-call pairs get the first call's noise or zero, and a zero base), and
    the diffusion noise and timesteps, all from the step's generator."""
    res = model.res

    def batch(step: int, g: torch.Generator) -> dict[str, torch.Tensor]:
        images, targets, prevs, bases, texts = [], [], [], [], []
        for s in torch.randint(0, len(samples), (batch_size,), generator=g).tolist():
            e, i = samples[s]
            frame = frame_tensor(videos.rgb[e][i])
            flows = videos.flow[e]
            # a frame with no previous motion (i < k) or an end frame (zero motion, its previous flow not in
            # data/flow) is trained as a rollout's first call: System2.predict with prev_px None
            prev_known = videos.k <= i < len(flows)
            target = flow_tensor(flows[i, 0]) if i < len(flows) else torch.zeros(2, *frame.shape[1:])
            prev = flow_tensor(flows[i, 1]) if prev_known else torch.zeros_like(target)
            top, left, side = _crop(g, frame.shape[-1], cfg.crop_scale)
            crop = (slice(None), slice(top, top + side), slice(left, left + side))
            images.append(_resize(frame[crop], res))
            unit = side / res  # pixels of the crop per UNet pixel: vectors shrink with the image
            targets.append(model.to_unit(_resize(target[crop], res)[None], unit)[0])
            p = model.to_unit(_resize(prev[crop], res)[None], unit)[0]
            if not prev_known:
                p = torch.randn(p.shape, generator=g) if model.first_prev == "noise" else torch.zeros_like(p)
            elif float(torch.rand((), generator=g)) < cfg.prev_corrupt:  # §6.5.4: a random amount of noise,
                amount = float(torch.rand((), generator=g)) * cfg.prev_noise_max * float(p.square().mean().sqrt())
                p = p + amount * torch.randn(p.shape, generator=g)  # up to the flow's own RMS
            prevs.append(p)
            bases.append(model.base(p[None])[0] if prev_known else torch.zeros_like(p))
            texts.append(torch.from_numpy(videos.text[e]))
        target = torch.stack(targets)
        return {"image": torch.stack(images), "target": target, "prev": torch.stack(prevs),
                "base": torch.stack(bases), "text": torch.stack(texts), "noise": torch.randn(target.shape, generator=g),
                "timesteps": torch.randint(0, cfg.train_timesteps, (batch_size,), generator=g)}

    return batch


# --- System 1 (LTM-S) and BC-Scratch -----------------------------------------------------------------------------

def action_samples(videos: DemoVideos, sys1_steps: int) -> list[tuple[int, int, int]]:
    """(episode, i, j): the action a_{i+j} for j < sys1_steps taken from frame x_{i+j} (eq 6.3)."""
    out = []
    for e, acts in enumerate(videos.actions):
        out += [(e, i, j) for i in range(len(acts)) for j in range(sys1_steps) if i + j < len(acts)]
    return out


def chunk_samples(videos: DemoVideos, sys1_steps: int) -> list[tuple[int, int, int]]:
    """(episode, i, 0) with all of a_i … a_{i+sys1_steps−1} recorded: the multi-action decoder's targets."""
    return [(e, i, 0) for e, acts in enumerate(videos.actions) for i in range(len(acts) - sys1_steps + 1)]


def policy_sample(videos: DemoVideos, sample: tuple[int, int, int], kind: str, sys1_steps: int = 1,
                  zero_flow: bool = False) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """One (input, instruction, target) of policy_batch_fn's batches; zero_flow: System 1's motion channel zeroed
    (what it reads from a source with no motion)."""
    e, i, j = sample
    current = frame_tensor(videos.rgb[e][i + j])
    if kind in ("ltm_s", "same_freq"):
        flows = videos.flow[e]
        flow = flow_tensor(flows[i, 0]) if i < len(flows) and not zero_flow else \
            torch.zeros(2, *current.shape[1:])
        x = ltm_s_input(frame_tensor(videos.rgb[e][i])[None], current[None], flow[None])[0]
    else:
        x = current
    n = sys1_steps if kind == "same_freq" else 1
    return x, torch.from_numpy(videos.text[e]), torch.from_numpy(videos.actions[e][i + j:i + j + n].reshape(-1))


def policy_batch_fn(videos: DemoVideos, samples: list[tuple[int, int, int]], kind: str,
                    cfg: PolicyTrainConfig, sys1_steps: int = 1) -> BatchFn:
    """kind "ltm_s": input [x_i, x_{i+j}, y_{i,i+k}] (the demo flow; zero motion past the last flow row), target
    a_{i+j}; "same_freq": input [x_i, x_i, y_{i,i+k}], target a_i … a_{i+sys1_steps−1} (flattened); "bc": input
    x_{i+j} with the instruction, target a_{i+j}."""

    def batch(step: int, g: torch.Generator) -> dict[str, torch.Tensor]:
        drawn = [policy_sample(videos, samples[s], kind, sys1_steps)
                 for s in torch.randint(0, len(samples), (cfg.train.batch_size,), generator=g).tolist()]
        xs, texts, actions = zip(*drawn, strict=True)
        return {"x": torch.stack(xs), "text": torch.stack(texts), "action": torch.stack(actions)}

    return batch


@torch.no_grad()
def action_error(model: torch.nn.Module, videos: DemoVideos, kind: str, sys1_steps: int, zero_flow: bool = False,
                 limit: int = 2000, batch: int = 64) -> float:
    """Mean squared action error of a policy over (at most `limit`, evenly spaced) samples of held-out demos, fed
    their own flow or (zero_flow) none: whether System 1 reads its motion channel (issue: oracle gates)."""
    samples = action_samples(videos, sys1_steps if kind == "ltm_s" else 1)
    if limit and len(samples) > limit:
        samples = [samples[int(i)] for i in np.round(np.linspace(0, len(samples) - 1, limit))]
    model.eval()
    device = next(model.parameters()).device
    total, count = 0.0, 0
    for at in range(0, len(samples), batch):
        xs, texts, actions = zip(*(policy_sample(videos, s, kind, sys1_steps, zero_flow)
                                   for s in samples[at:at + batch]), strict=True)
        pred = model(torch.stack(xs).to(device), torch.stack(texts).to(device)).float().cpu()
        total += float(((pred - torch.stack(actions)) ** 2).sum())
        count += int(torch.stack(actions).numel())
    return total / max(count, 1)
