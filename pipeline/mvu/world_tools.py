"""The vision tools on every world video (§5.3.1): captioner, detector and tracker give each video's GOI / OSL / OMT
(§5.3.3), beside the world's exact (oracle) lists, and the tools' accuracy against the world's objects and tracks."""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

from pipeline.boxes.detect import ColourShapeDetector
from pipeline.data.videos import WorldVideos, uniform_frames
from pipeline.mvu.extract import Timer, caption_texts, oracle_modalities, tool_modalities
from pipeline.mvu.params import MVUConfig
from pipeline.mvu.rows import Context
from pipeline.mvu.templates import parse_object_list
from pipeline.mvu.tracker import Track, Tracker, idf1_many
from pipeline.mvu.vlm import Captioner


def world_modalities(world: WorldVideos, cfg: MVUConfig, captioner: Captioner, detector: Any, tracker: Tracker,
                     timer: Timer) -> tuple[Context, dict[str, Any]]:
    """The rows' context for every video (centre frames, tool and oracle lists, the tools on other frame counts,
    the captions), and the tools' accuracy: GOI precision / recall of each name source against the world's objects
    on the captioned frames, and the tracker's IDF1 against the exact tracks."""
    t = world.frames.shape[1]
    h, w = world.frames.shape[2:4]
    cap_idx, det_idx = uniform_frames(t, cfg.tools.caption_frames), uniform_frames(t, cfg.tools.detect_frames)
    captioned = sorted(set(cap_idx).union(*(uniform_frames(t, n) for n in cfg.llovi_frames)))
    ctx = Context({}, {}, {}, {}, {}, {}, {n: {} for n in cfg.frame_counts})
    pairs, goi_hits = [], {"captioner": [0, 0, 0], "detector": [0, 0, 0]}
    for i, vid in enumerate(world.ids):
        frames = world.frames[i]
        start = time.perf_counter()
        texts = dict(zip(captioned, caption_texts(captioner, frames[captioned]), strict=True))  # each frame once
        timer.add("captioner", start, len(captioned))
        names = [parse_object_list(texts[f]) for f in cap_idx]
        oracle = oracle_modalities(world.objects[i], det_idx, w, h, cap_idx)
        truth = set(oracle.goi)
        detected = list(dict.fromkeys(d.category for f in cap_idx for d in detector(frames[f]))) \
            if isinstance(detector, ColourShapeDetector) else []
        for source, got in (("captioner", {n for per in names for n in per}), ("detector", set(detected))):
            goi_hits[source][0] += len(got & truth)
            goi_hits[source][1] += len(got)
            goi_hits[source][2] += len(truth)
        goi = {"captioner": None, "detector": detected, "oracle": oracle.goi}[cfg.tools.goi_source]
        detected_frames: dict[int, list] = {}  # this video's detections a frame, shared by every frame count
        tools = tool_modalities(frames, names, detector, tracker, cfg.tools.detect_frames, timer, goi, detected_frames)
        pairs.append((list(tools.tracks), _truth_tracks(oracle.tracks, det_idx)))
        for n in cfg.frame_counts:
            ctx.by_frames[n][vid] = tool_modalities(frames, names, detector, tracker, n, timer, goi, detected_frames)
        ctx.frames[vid], ctx.videos[vid], ctx.captions[vid] = frames[t // 2], frames, texts
        ctx.tools[vid], ctx.oracle[vid] = tools, oracle
    goi_acc = {s: {"precision": tp / max(n, 1), "recall": tp / max(m, 1)} for s, (tp, n, m) in goi_hits.items()}
    return ctx, {"goi": goi_acc, "tracker": idf1_many(pairs), "goi_source": cfg.tools.goi_source}


def _truth_tracks(tracks: Sequence[Track], frames: Sequence[int]) -> dict[int, dict[int, tuple]]:
    """Exact tracks in the tracker's frame numbering (0..len(frames)-1)."""
    pos = {f: k for k, f in enumerate(frames)}
    return {t.track_id: {pos[f]: b for f, b in zip(t.frames, t.boxes, strict=True)} for t in tracks}
