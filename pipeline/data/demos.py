"""Stage `demos`: MetaWorld expert rollouts with RGB, metric depth, segmentation, actions (docs/design.md §3, §5).

Every (task, camera, train seed) is one episode, rolled out by the scripted expert and rendered in
spawned worker processes (one OpenGL context each). Outputs under out_dir:

    episodes.parquet   one row per kept episode (schema "episodes")
    steps.parquet      one row per step: obs before the action, action, reward, success after it
    episodes/<episode_id>/{rgb,depth,seg,geom}.npy, poses.npy, cameras.npy, camera.json
                       N = num_steps + 1 frames (0 = reset); geom, poses and cameras feed exact flow

Episodes of demos.val_seeds and demos.test_seeds are held out (episodes.parquet `split`): nothing trains on
them; they score flow estimators (and later models) on unseen object placements. Split `pretrain` holds the
action-free videos of other tasks (demos.pretrain) that LangToMo's System 2 pre-trains on.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from pipeline.data import metaworld as mw
from pipeline.data.demos_params import DemosConfig
from pipeline.errors import LangvideoError
from pipeline.io import atomic_dir, save_npy, write_json, write_table
from pipeline.report import markdown_table, write_report


@dataclass(frozen=True)
class EpisodeSpec:
    task: str
    camera: str
    seed: int
    split: str
    resolution: int
    max_steps: int
    steps_after_success: int


def episode_id(task: str, camera: str, seed: int) -> str:
    return f"{task}__{camera}__{seed:04d}"


def episode_specs(cfg: DemosConfig) -> list[EpisodeSpec]:
    """Tasks × cameras × train seeds, in this fixed order (the order of every output table)."""
    for task in cfg.tasks:
        mw.check_task(task, "demos.tasks")
    for camera in cfg.cameras:
        mw.check_camera(camera, "demos.cameras")
    for task in cfg.pretrain.tasks:
        mw.check_task(task, "demos.pretrain.tasks")
    for camera in cfg.pretrain.cameras:
        mw.check_camera(camera, "demos.pretrain.cameras")
    specs = [EpisodeSpec(t, c, s, split, cfg.resolution, cfg.max_steps, cfg.steps_after_success)
             for split, seeds in cfg.split_seeds().items() for t in cfg.tasks for c in cfg.cameras
             for s in seeds.seeds()]
    return specs + [EpisodeSpec(t, c, s, "pretrain", cfg.resolution, cfg.max_steps, cfg.steps_after_success)
                    for t in cfg.pretrain.tasks for c in cfg.pretrain.cameras for s in cfg.pretrain.seeds.seeds()]


@dataclass
class Rollout:
    rgb: np.ndarray        # uint8 (N, H, W, 3)
    depth: np.ndarray      # float32 (N, H, W), metres
    seg: np.ndarray        # uint8 (N, H, W), 0 other / 1 object / 2 gripper
    geom: np.ndarray       # int16 (N, H, W), the geom each pixel shows, -1 for none
    poses: np.ndarray      # float64 (N, ngeom, 3, 4), [R | t] of every geom
    cameras: np.ndarray    # float64 (N, 4, 4), cam_to_world of every frame
    actions: np.ndarray    # float32 (N-1, 4)
    obs: np.ndarray        # float32 (N-1, 39), before each action
    rewards: np.ndarray    # float32 (N-1,)
    success: np.ndarray    # bool (N-1,), after each action
    first_success_step: int  # -1 when never successful
    K: np.ndarray          # 3x3 intrinsics of the flipped frames
    cam_to_world: np.ndarray  # 4x4 camera pose at frame 0 (moving cameras such as gripperPOV change later)
    render_s: float


def rollout(menv: mw.MetaWorldEnv, max_steps: int, steps_after_success: int) -> Rollout:
    """Run the scripted expert from reset; stop at first success + steps_after_success, or at max_steps."""
    policy = mw.expert(menv.task)
    obs = menv.reset()
    K, cam_to_world = mw.camera_matrices(menv)
    frames, poses, cams, acts, obss, rews, succ = [], [], [], [], [], [], []
    render_s, first = 0.0, -1

    def snap() -> None:
        nonlocal render_s
        t0 = time.perf_counter()
        frames.append(mw.render_with_geoms(menv))
        render_s += time.perf_counter() - t0
        poses.append(mw.geom_poses(menv.data))
        cams.append(mw.camera_matrices(menv)[1])

    snap()
    for t in range(max_steps):
        obss.append(obs.astype(np.float32))
        # clipped to the action space as the env clips it, so stored actions replay exactly; the policies
        # edit their obs in place, hence the copy
        action = np.clip(policy.get_action(obs.copy()), -1.0, 1.0).astype(np.float32)
        obs, reward, success, _ = menv.step(action)
        acts.append(action)
        rews.append(reward)
        succ.append(success)
        snap()
        if success and first < 0:
            first = t
        if first >= 0 and t >= first + steps_after_success:
            break
    rgb, depth, seg, geom = (np.stack(x) for x in zip(*frames, strict=True))
    return Rollout(rgb, depth, seg, geom, np.stack(poses), np.stack(cams), np.stack(acts), np.stack(obss),
                   np.asarray(rews, np.float32), np.asarray(succ, bool), first, K, cam_to_world, render_s)


def write_episode(folder: Path, ro: Rollout, camera: str) -> None:
    save_npy(folder / "rgb.npy", ro.rgb)
    save_npy(folder / "depth.npy", ro.depth)
    save_npy(folder / "seg.npy", ro.seg)
    save_npy(folder / "geom.npy", ro.geom)
    save_npy(folder / "poses.npy", ro.poses)
    save_npy(folder / "cameras.npy", ro.cameras)
    write_json(folder / "camera.json", {"camera": camera, "resolution": int(ro.rgb.shape[1]),
                                        "K": ro.K.tolist(), "cam_to_world": ro.cam_to_world.tolist(),
                                        "flipped": True})


def run_episode(spec: EpisodeSpec, episodes_dir: str, keep_failed: bool) -> dict[str, Any]:
    """Worker body: roll out one episode, write its arrays if kept, return its table rows."""
    eid = episode_id(spec.task, spec.camera, spec.seed)
    menv = mw.make_env(spec.task, spec.camera, spec.seed, spec.resolution)
    ro = rollout(menv, spec.max_steps, spec.steps_after_success)
    success, n = ro.first_success_step >= 0, len(ro.actions)
    kept = success or keep_failed
    if kept:
        write_episode(Path(episodes_dir) / eid, ro, spec.camera)
    episode = {"episode_id": eid, "task": spec.task, "camera": spec.camera, "seed": spec.seed, "split": spec.split,
               "num_steps": n, "success": success, "first_success_step": ro.first_success_step,
               "height": spec.resolution, "width": spec.resolution, "instruction": mw.INSTRUCTIONS[spec.task],
               "object_name": menv.object_name}
    steps = {"episode_id": [eid] * n, "step": list(range(n)), "action": ro.actions.tolist(),
             "obs": ro.obs.tolist(), "reward": ro.rewards.tolist(), "success": ro.success.tolist()}
    return {"episode": episode, "steps": steps, "kept": kept, "frames": n + 1, "render_s": ro.render_s}


def _init_worker() -> None:
    os.environ.setdefault("LP_NUM_THREADS", "1")  # one llvmpipe thread per worker: the workers fill the cores
    mw.close_renderers_at_exit()


def _work(args: tuple[EpisodeSpec, str, bool]) -> dict[str, Any]:
    return run_episode(*args)


def _report(cfg: DemosConfig, results: list[dict[str, Any]], wall_s: float
            ) -> tuple[dict[str, Any], str, dict[str, float]]:
    """The stage's metrics and markdown (the same for the same params) and its timings (which vary)."""
    eps = [r["episode"] for r in results]
    kept = [r for r in results if r["kept"]]
    rendered = sum(r["frames"] for r in results)
    render_s = sum(r["render_s"] for r in results)
    per_task = {t: [e for e in eps if e["task"] == t] for t in [*cfg.tasks, *cfg.pretrain.tasks]}
    rate = {t: float(np.mean([e["success"] for e in v])) for t, v in per_task.items()}
    metrics = {
        "episodes_attempted": len(eps), "episodes_kept": len(kept), "frames": sum(r["frames"] for r in kept),
        "frames_rendered": rendered, "success_rate": rate,
        "success_overall": float(np.mean([e["success"] for e in eps])),
        "resolution": cfg.resolution, "cameras": list(cfg.cameras),
        "episodes_kept_by_split": {split: sum(r["episode"]["split"] == split for r in kept)
                                   for split in [*cfg.split_seeds(), "pretrain"]},
    }
    timings = {"render_fps": rendered / render_s if render_s > 0 else 0.0,  # RGB + depth + seg a frame, a process
               "wall_s": round(wall_s, 2), "workers": cfg.workers}
    rows = []
    for t, v in per_task.items():
        steps = [e["first_success_step"] + 1 for e in v if e["success"]]
        rows.append([t, mw.INSTRUCTIONS[t], len(v), sum(e["success"] for e in v), rate[t],
                     float(np.mean(steps)) if steps else None])
    failed = [e["episode_id"] for e in eps if not e["success"]]
    headers = ["task", "instruction", "episodes", "successes", "success rate", "mean steps to success"]
    md = (f"# demos: MetaWorld expert rollouts\n\n"
          f"{len(eps)} episodes ({len(cfg.tasks)} tasks × cameras {', '.join(cfg.cameras)} × seeds: "
          + ", ".join(f"{split} {r.start}..{r.stop - 1}" for split, r in cfg.split_seeds().items())
          + (f"; pre-training videos (action-free, §6.3): {len(cfg.pretrain.tasks)} other tasks × cameras "
             f"{', '.join(cfg.pretrain.cameras)} × seeds {cfg.pretrain.seeds.start}..{cfg.pretrain.seeds.stop - 1}"
             if cfg.pretrain.tasks else "")
          + f"), {cfg.resolution}² px, {len(kept)} kept ("
          + ", ".join(f"{n} {split}" for split, n in metrics["episodes_kept_by_split"].items())
          + f"; val and test are held out from all training), {metrics['frames']} frames. Expert success "
          f"{metrics['success_overall']:.3f} overall. Render speed and wall time: timings/demos.json.\n\n"
          + markdown_table(headers, rows)
          + f"\nFailed episodes: {', '.join(failed) if failed else 'none'}.\n")
    return metrics, md, timings


def run_demos(cfg: DemosConfig, out_dir: Path, reports_dir: Path) -> dict:
    """Stage entry point. No params seed: the env seeds are the train_seeds themselves and the expert is
    deterministic, so MetaWorld seed s here is seed s of the AVDC protocol."""
    t0 = time.perf_counter()
    specs = episode_specs(cfg)  # rejects unknown tasks and cameras before any process starts
    out_dir = Path(out_dir)
    results: list[dict[str, Any]] = []
    ctx = mp.get_context("spawn")  # no fork after an OpenGL context exists (docs/design.md §3)
    with atomic_dir(out_dir, "demos") as partial:  # built aside, swapped in when complete
        (partial / "episodes").mkdir()
        jobs = [(s, str(partial / "episodes"), cfg.keep_failed) for s in specs]
        # a worker that dies (e.g. in the GL driver) raises BrokenProcessPool here instead of hanging
        workers = min(cfg.workers, len(jobs))
        with ProcessPoolExecutor(workers, mp_context=ctx, initializer=_init_worker) as pool, \
                tqdm(total=len(jobs), desc="demos", unit="episode") as bar:
            for r in pool.map(_work, jobs):  # in job order: outputs do not depend on which worker ran what
                results.append(r)
                bar.update()
                bar.set_postfix(success=f"{sum(x['episode']['success'] for x in results)}/{len(results)}")
        kept = [r for r in results if r["kept"]]
        # nothing for the flow and LangToMo stages to learn from: fail instead of an empty folder
        if not any(r["episode"]["split"] == "train" for r in kept):
            raise LangvideoError(f"demos: the expert failed every training episode ({', '.join(cfg.tasks)} × "
                             f"{', '.join(cfg.cameras)} × seeds {cfg.train_seeds.start}..{cfg.train_seeds.stop - 1})"
                             "; raise demos.max_steps, add train_seeds, or set demos.keep_failed: true")
        write_table(partial / "episodes.parquet", [r["episode"] for r in kept], "episodes")
        write_table(partial / "steps.parquet",
                    {k: [v for r in kept for v in r["steps"][k]] for k in results[0]["steps"]}, "steps")
    metrics, md, timings = _report(cfg, results, time.perf_counter() - t0)
    write_report(reports_dir, "demos", metrics, md, timings)
    print(f"demos: {metrics['episodes_kept']}/{metrics['episodes_attempted']} episodes kept, "
          f"{metrics['frames']} frames, expert success {metrics['success_overall']:.3f}, "
          f"{timings['render_fps']:.0f} render frames/s, {timings['wall_s']:.0f} s")
    return metrics
