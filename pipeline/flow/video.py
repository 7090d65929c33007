"""`langvideo flow VIDEO --out DIR`: flow of any video file, with colour-wheel and arrow renderings."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np
from tqdm import tqdm

from pipeline.errors import ArtifactError, ConfigError
from pipeline.flow.estimators import make_estimator, resolve_auto
from pipeline.flow.viz import color_wheel, draw_arrows, flow_to_rgb, write_png
from pipeline.io import atomic_dir, atomic_path, check_replaceable, save_npy, write_json

STAGE = "flow-video"  # the marker of folders `langvideo flow VIDEO --out` makes


def read_video(path: Path, max_side: int = 0, max_frames: int = 0) -> tuple[np.ndarray, float]:
    """All frames (T, H, W, 3) uint8 RGB and the frame rate; frames larger than max_side are shrunk."""
    if not path.is_file():
        raise ArtifactError(f"{path}: video file not found; check the path")
    cap = cv2.VideoCapture(str(path))
    try:
        if not cap.isOpened():
            raise ArtifactError(f"{path}: cannot open as a video (corrupt or unsupported format); "
                                "re-encode it, e.g. `ffmpeg -i IN -c:v libx264 OUT.mp4`")
        fps = cap.get(cv2.CAP_PROP_FPS) or 0.0
        declared = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))  # from the container; <= 0 when it does not say
        frames = []
        while not max_frames or len(frames) < max_frames:
            ok, bgr = cap.read()
            if not ok:
                break
            h, w = bgr.shape[:2]
            if max_side and max(h, w) > max_side:
                s = max_side / max(h, w)
                size = (max(1, round(w * s)), max(1, round(h * s)))
                bgr = cv2.resize(bgr, size, interpolation=cv2.INTER_AREA)
            frames.append(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
    finally:
        cap.release()
    wanted = min(declared, max_frames) if max_frames else declared
    if 0 < len(frames) < wanted:  # a flow of the readable prefix would pass for the whole video
        raise ArtifactError(f"{path}: decoding stopped after {len(frames)} of the {declared} frames the file "
                            "declares (truncated or corrupt); re-encode or re-download it")
    if len(frames) < 2:
        raise ArtifactError(f"{path}: {len(frames)} readable frame(s); a flow needs at least 2 "
                            "(the file is corrupt, empty or not a video)")
    return np.stack(frames), fps if fps > 0 else 25.0


def write_mp4(path: Path, frames: list[np.ndarray], fps: float) -> None:
    """RGB frames -> MP4 (OpenCV's mp4v codec), written atomically."""
    h, w = frames[0].shape[:2]
    with atomic_path(path) as tmp:
        tmp_mp4 = tmp.with_suffix(".mp4")  # the writer picks the container from the suffix
        writer = cv2.VideoWriter(str(tmp_mp4), cv2.VideoWriter_fourcc(*"mp4v"), fps, (w, h))
        if not writer.isOpened():
            raise ArtifactError(f"{path}: OpenCV cannot write MP4 here (no mp4v encoder)")
        for frame in frames:
            writer.write(cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))
        writer.release()
        tmp_mp4.replace(tmp)


def run_video(video: Path, out_dir: Path, estimator: str = "auto",
              model_dir: Path | None = Path("models/flow"), offset: int = 1, max_side: int = 256,
              max_frames: int = 0, device: str = "auto") -> dict[str, Any]:
    """Flow x_t -> x_{t+offset} of every frame: flow.npy (T−offset, H, W, 2) float16, PNGs and MP4s.

    Writes out_dir/flow.npy, color/NNNN.png, arrows/NNNN.png, flow_color.mp4, flow_arrows.mp4, wheel.png
    and summary.json, as one folder swapped in whole (no PNGs of an earlier, longer video survive). Flow is in
    pixels of the (possibly shrunk) frames. estimator "auto": the method model_dir/ranking.json ranks best on
    the flow stage's held-out val benchmarks.
    """
    video, out_dir = Path(video), Path(out_dir)
    if offset < 1:
        raise ConfigError(f"--offset {offset}: must be at least 1")
    check_replaceable(out_dir, STAGE)
    frames, fps = read_video(video, max_side, max_frames)
    chosen = resolve_auto(model_dir, "auto") if estimator == "auto" else estimator
    estimate = make_estimator(chosen, model_dir if chosen == "raft" else None, device=device)
    if offset >= len(frames):
        raise ConfigError(f"--offset {offset}: {video} has only {len(frames)} frames")
    n = len(frames) - offset
    flows = np.empty((n, *frames.shape[1:3], 2), np.float32)
    for s in tqdm(range(0, n, 16), desc=f"flow {video.name}", unit="batch"):
        e = min(s + 16, n)
        flows[s:e] = estimate(frames[s:e], frames[s + offset:e + offset])
    magnitude = np.linalg.norm(flows, axis=-1)
    scale = float(np.percentile(magnitude, 99)) or 1.0  # one colour scale for the video
    step = max(8, min(frames.shape[1:3]) // 16)
    upscale = max(1, 256 // max(frames.shape[1:3]))
    color, arrows = [], []
    with atomic_dir(out_dir, STAGE) as partial:
        for t in range(n):
            color.append(flow_to_rgb(flows[t], scale))
            arrows.append(draw_arrows(frames[t], flows[t], step=step, upscale=upscale, gain=step / (2 * scale)))
            write_png(partial / "color" / f"{t:04d}.png", color[-1])
            write_png(partial / "arrows" / f"{t:04d}.png", arrows[-1])
        write_mp4(partial / "flow_color.mp4", color, fps)
        write_mp4(partial / "flow_arrows.mp4", arrows, fps)
        write_png(partial / "wheel.png", color_wheel(128))
        save_npy(partial / "flow.npy", flows.astype(np.float16))
        summary = {"video": str(video), "frames": len(frames), "pairs": n, "offset": offset,
                   "estimator": chosen, "requested": estimator,
                   "size": list(frames.shape[1:3]), "color_scale_px": scale,
                   "mean_magnitude_px": float(magnitude.mean())}
        write_json(partial / "summary.json", summary)
    how = f"{chosen}, ranked best by {model_dir / 'ranking.json'}" if estimator == "auto" else chosen
    print(f"flow: {n} pairs of {video.name} ({frames.shape[2]}×{frames.shape[1]}, estimator {how}) -> {out_dir}")
    return summary
