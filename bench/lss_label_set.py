"""Which `world.typical_actor` lets Table 3.4's zero-shot claim be tested? CLIP† (the image tower's frame mean, the
video encoder at step 0) on the world's val videos, rendered at each candidate share of typical actors, against
the typical-actor labels and the pure-motion ones, beside chance and the majority class. A share is usable when
CLIP† on the typical-actor labels is above chance and below ceiling. Reads the val split only.

    python bench/lss_label_set.py --tower models/itp                                # the fixture world's params
    python bench/lss_label_set.py --tower models/itp --tier configs/quality.yaml    # the quality world's
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from pipeline.concepts.labels import world_action_labels, world_typical_labels
from pipeline.data.world import render, sample_video
from pipeline.data.world_qa import MOTIONS, TYPICAL_ACTORS
from pipeline.itp.modeling_itp import ImageTower
from pipeline.lss.evaluate import video_features, zero_shot_accuracy
from pipeline.lss.modeling_lss import VideoEncoder, tower_logit_scale
from pipeline.params import load_all_params
from pipeline.report import markdown_table
from pipeline.text import load_encoder


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--tier", type=Path, default=None, help="a tier file merged over params (its world section)")
    ap.add_argument("--tower", type=Path, default=Path("models/itp"))
    ap.add_argument("--shares", default="0,0.25,0.5,0.75,1", help="candidate world.typical_actor values")
    args = ap.parse_args()
    p = load_all_params(args.params, args.tier)
    tower = ImageTower.from_pretrained(args.tower)
    encoder = VideoEncoder(tower, p.lss.views.frames).eval()
    text = load_encoder(tower.config["text"])
    prompt = p.concepts.prompt
    classes = {name: torch.from_numpy(text.encode([prompt.format(label=lab) for lab in labels]))
               for name, labels in (("typical", world_typical_labels()), ("motion", world_action_labels()))}
    scale, rows = tower_logit_scale(tower), []
    for share in (float(s) for s in args.shares.split(",")):
        cfg = p.world.model_copy(update={"typical_actor": share})
        specs = [s for s in (sample_video(cfg, p.seed, i) for i in range(cfg.num_videos)) if s.split == "val"]
        frames = np.stack([render(s, cfg.num_frames)[0] for s in specs])
        labels = torch.tensor([MOTIONS.index(s.motion) for s in specs])
        tied = np.mean([(s.objects[s.actor].color, s.objects[s.actor].category) == TYPICAL_ACTORS[s.motion]
                        for s in specs])
        f = video_features(encoder, frames, p.lss.eval)
        zs = {k: zero_shot_accuracy(f, c, labels, scale) for k, c in classes.items()}
        majority = np.bincount(labels.numpy()).max() / len(labels)
        rows.append([share, len(specs), 100 * tied, 100 * zs["typical"], 100 * zs["motion"], 100 / len(MOTIONS),
                     100 * majority])
    print(f"CLIP† zero-shot top-1 % on the world's val videos (tower {args.tower}, scale {scale:.3g})\n")
    print(markdown_table(["typical_actor", "val videos", "typical actors %", "typical-actor labels",
                          "motion labels", "chance", "majority class"], rows))


if __name__ == "__main__":
    main()
