"""Frame pairs with exact ground-truth flow from the shapes world (data/world, docs/design.md §5)."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import torch

from pipeline.errors import ArtifactError
from pipeline.flow.augment import augment_pair
from pipeline.flow.pairs import FlowPairs
from pipeline.io import load_npy, read_table

SUBDIRS = ("frames", "flow_gt", "occlusion", "masks")


class WorldPairs:
    """Every (x_t, x_{t+1}) pair of one split, read from memory-mapped per-video arrays."""

    def __init__(self, world_dir: str | Path, split: str) -> None:
        self.world_dir = world_dir = Path(world_dir)
        videos = read_table(world_dir / "videos.parquet", "videos").to_pylist()
        self.video_ids = sorted(v["video_id"] for v in videos if v["split"] == split)
        if not self.video_ids:
            raise ArtifactError(f"{world_dir / 'videos.parquet'}: no videos in split '{split}'; "
                                "raise world.num_videos or the split fractions")
        self.frames, self.flows, self.occlusion, self.masks = [], [], [], []
        for vid in self.video_ids:
            f = load_npy(world_dir / "frames" / f"{vid}.npy", np.uint8, 4)
            fl = load_npy(world_dir / "flow_gt" / f"{vid}.npy", np.float32, 4)
            occ = load_npy(world_dir / "occlusion" / f"{vid}.npy", np.uint8, 3)
            m = load_npy(world_dir / "masks" / f"{vid}.npy", np.uint8, 3)
            t, h, w = f.shape[:3]
            if fl.shape != (t - 1, h, w, 2) or occ.shape != (t - 1, h, w) or m.shape != (t, h, w):
                raise ArtifactError(f"{world_dir}: arrays of video {vid} disagree: frames {f.shape}, flow_gt "
                                    f"{fl.shape}, occlusion {occ.shape}, masks {m.shape}; "
                                    "rerun the world stage")
            self.frames.append(f)
            self.flows.append(fl)
            self.occlusion.append(occ)
            self.masks.append(m)
        # pair i = (video v, frame t): x_t -> x_{t+1}
        self.index = np.array([(v, t) for v, fl in enumerate(self.flows) for t in range(len(fl))], np.int64)
        sizes = {f.shape[1:3] for f in self.frames}
        if len(sizes) != 1:
            raise ArtifactError(f"{world_dir}: videos of split '{split}' differ in size {sorted(sizes)}")
        self.size: tuple[int, int] = sizes.pop()

    def __len__(self) -> int:
        return len(self.index)

    def pair(self, i: int) -> tuple[np.ndarray, ...]:
        """x_t, x_{t+1} (H, W, 3) uint8; flow (H, W, 2) px; valid (non-occluded) and objects (H, W) bool.

        The flow lives on the pixels of x_t, so `objects` is the object mask of x_t.
        """
        v, t = self.index[i]
        return (self.frames[v][t], self.frames[v][t + 1], self.flows[v][t],
                self.occlusion[v][t] == 0, self.masks[v][t] > 0)

    def pairs(self, idx: np.ndarray) -> FlowPairs:
        """Pairs `idx` stacked as a benchmark split (the object masks are not needed to score)."""
        return FlowPairs.stack([self.pair(int(i))[:4] for i in idx])

    def fingerprint(self) -> str:
        """Identity of the data: the videos table and the name, size and modification time of every array."""
        h = hashlib.sha256((self.world_dir / "videos.parquet").read_bytes())
        for vid in self.video_ids:
            for sub in SUBDIRS:
                st = (self.world_dir / sub / f"{vid}.npy").stat()
                h.update(f"{sub}/{vid} {st.st_size} {st.st_mtime_ns}".encode())
        return h.hexdigest()

    def donor(self, g: torch.Generator) -> tuple[torch.Tensor, torch.Tensor] | None:
        """A random object of a random frame: its box's colours (3, h, w) and mask (h, w), or None."""
        v = int(torch.randint(0, len(self.frames), (), generator=g))
        t = int(torch.randint(0, len(self.frames[v]), (), generator=g))
        ids = np.unique(self.masks[v][t])
        ids = ids[ids > 0]
        if not len(ids):
            return None
        k = ids[int(torch.randint(0, len(ids), (), generator=g))]
        ys, xs = np.nonzero(self.masks[v][t] == k)
        box = np.s_[ys.min():ys.max() + 1, xs.min():xs.max() + 1]
        patch = torch.from_numpy(np.array(self.frames[v][t][box])).permute(2, 0, 1).float()
        return patch, torch.from_numpy(self.masks[v][t][box] == k)

    def sample(self, i: int, g: torch.Generator, crop: int, max_shift: int = 0, paste_shift: int = 0
               ) -> tuple[torch.Tensor, ...]:
        """Pair i augmented: image1, image2 (3,c,c) 0..255, flow (2,c,c), valid, objects (c,c)."""
        a, b, flow, valid, objects = self.pair(i)
        img1, img2 = (torch.from_numpy(np.array(x)).permute(2, 0, 1).float() for x in (a, b))  # copies
        flow_t = torch.from_numpy(np.array(flow)).permute(2, 0, 1)
        valid_t, objects_t = torch.from_numpy(valid).float(), torch.from_numpy(objects).float()
        donor = self.donor(g) if paste_shift else None
        return augment_pair(img1, img2, flow_t, valid_t, objects_t, g, crop, max_shift, donor, paste_shift)
