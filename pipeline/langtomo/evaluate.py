"""Stage `eval_metaworld`: every policy on the same (task, camera, seed) starts, episodes in spawned worker
processes (each running a batch in lockstep with one renderer per env), success = info["success"] within
max_steps (§6.3.1, AVDC's protocol). The table is reports/metaworld.{json,md} (the issue's names); the stage's own
reports/eval_metaworld.{json,md} give the overall rates and point to it."""

from __future__ import annotations

import hashlib
import multiprocessing as mp
import os
import time
import zlib
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import diffusers  # noqa: F401  (before mujoco and cv2: the other order crashed, docs/design.md §3)
import numpy as np
import torch
from tqdm import tqdm

from pipeline.data import metaworld as mw
from pipeline.errors import ConfigError
from pipeline.flow.estimators import make_estimator
from pipeline.flow.modeling_flow import RAFTFlow
from pipeline.io import atomic_dir, check_replaceable
from pipeline.langtomo.eval_params import EvalMetaWorldConfig, PolicyName, parse_policy
from pipeline.langtomo.figures import write_demo_sweep_plot
from pipeline.langtomo.metaworld_report import (
    eval_metaworld_markdown,
    metaworld_claims,
    metaworld_gates,
    metaworld_markdown,
    metaworld_outcomes,
)
from pipeline.langtomo.modeling_policy import ActionRegressor
from pipeline.langtomo.modeling_system2 import System2
from pipeline.langtomo.policies import (
    LTMH,
    LTMS,
    BCScratch,
    Episode,
    Expert,
    FlowFn,
    LastFlow,
    LTMSSameFreq,
    OracleFlow,
    Random,
    System2Flow,
    ZeroFlow,
    exact_between,
)
from pipeline.langtomo.videos import write_rollout_video
from pipeline.report import write_report
from pipeline.report.claims import interval95
from pipeline.report.outcomes import outcomes_path, write_outcomes
from pipeline.text import load_encoder
from pipeline.train.device import precision_info


@dataclass(frozen=True)
class Job:
    policy: str
    task: str
    camera: str
    seed: int
    video: bool


@dataclass(frozen=True)
class Setup:
    """What every worker needs, sent once: the config, the models' folder, the flow estimator's name."""

    cfg: EvalMetaWorldConfig
    model_dir: str
    flow_model_dir: str
    estimator: str
    resolution: int
    period: int  # System 1 steps per System 2 call (langtomo.period)
    k: int  # the flow offset: System 2 forecasts x_i → x_{i+k}
    instructions: dict[str, list[float]]
    video_dir: str
    flow_pretrained: str | None = None  # flow.pretrained: the torchvision RAFT that made the demo flows
    flow_updates: int = 12


def start_seed(task: str, camera: str, seed: int) -> int:
    """The random state of an episode, fixed by (task, camera, seed): identical for every policy."""
    return zlib.crc32(f"{task}|{camera}|{seed}".encode())


_worker: dict[str, Any] = {}


def _init(setup: Setup) -> None:
    os.environ.setdefault("LP_NUM_THREADS", "1")
    torch.set_num_threads(1)  # the workers fill the cores (docs/design.md §3)
    mw.close_renderers_at_exit()  # the renderers serve every batch of this worker (one per task)
    _worker["setup"] = setup
    _worker["models"] = {}


def _model(name: str) -> Any:
    models, setup = _worker["models"], _worker["setup"]
    if name not in models:
        folder = Path(setup.model_dir) / name
        models[name] = System2.from_pretrained(folder) if name.startswith("system2") else \
            ActionRegressor.from_pretrained(folder)
    return models[name]


def _between(setup: Setup) -> FlowFn:
    if setup.estimator == "exact":
        return exact_between
    model: RAFTFlow | str = setup.flow_model_dir
    if setup.estimator == "raft" and setup.flow_pretrained:  # the same RAFT as the demo flows (§6.5.2)
        model = RAFTFlow.from_torchvision(setup.flow_pretrained, setup.flow_updates)
    estimate = make_estimator(setup.estimator, model, device="cpu")
    return lambda a, b: estimate(a.rgb[None], b.rgb[None])[0]


SYSTEM2_FOLDERS = {"system2": "system2", "zero_shot": "system2_pretrain"}  # motion source -> its System 2


def model_folders(row: PolicyName) -> list[str]:
    """The folders under models/langtomo a row loads: its System 1 or BC-Scratch first, then its System 2."""
    suffix = "" if row.demos is None else f"_n{row.demos}"
    fit = "" if row.fit is None else f"_fit_{row.fit}"
    folders = {"bc_scratch": ["bc_scratch" + suffix], "ltm_s": ["system1" + suffix + fit],
               "ltm_s_same_freq": ["system1_same_freq"]}.get(row.base, [])
    system2 = SYSTEM2_FOLDERS.get(row.source)
    return folders + ([system2] if row.base.startswith("ltm") and system2 else [])


def make_policy(name: str, setup: Setup) -> Any:
    cfg, period, row = setup.cfg, setup.period, parse_policy(name)
    folders = model_folders(row)
    if row.base == "expert":
        return Expert()
    if row.base == "random":
        return Random()
    if row.base == "bc_scratch":
        return BCScratch(_model(folders[0]), cfg.bf16)
    source = System2Flow(_model(folders[-1]), cfg.bf16) if row.source in SYSTEM2_FOLDERS else \
        {"oracle": lambda: OracleFlow(_between(setup)), "zero_flow": ZeroFlow,
         "last_flow": lambda: LastFlow(_between(setup), period)}[row.source]()
    if row.base == "ltm_s":
        return LTMS(_model(folders[0]), source, period, cfg.bf16)
    if row.base == "ltm_s_same_freq":
        return LTMSSameFreq(_model(folders[0]), source, period, cfg.bf16)
    track = row.track or cfg.handcrafted.track
    return LTMH(cfg.handcrafted.model_copy(update={"track": track}), source, period)


def start_state(menv: mw.MetaWorldEnv, obs: np.ndarray) -> str:
    """A digest of an episode's initial simulator state: qpos, qvel and the goal-observable obs, which holds the
    task's object and goal positions. Equal digests: the same start, whichever policy then runs."""
    h = hashlib.sha256()
    for a in (menv.data.qpos, menv.data.qvel, obs):
        h.update(np.ascontiguousarray(a, np.float64).tobytes())
    return h.hexdigest()[:16]


def start_episode(job: Job, setup: Setup) -> tuple[Episode, str]:
    """The episode of job's (task, camera, seed) from the start those fix, the same for every policy, and that
    start's digest (start_state)."""
    menv = mw.make_env(job.task, job.camera, job.seed, setup.resolution)
    s = start_seed(job.task, job.camera, job.seed)
    obs = menv.reset()
    start = start_state(menv, obs)
    return Episode(menv, obs, torch.tensor([setup.instructions[job.task]]), np.random.default_rng(s),
                   torch.Generator().manual_seed(s), k=setup.k, seed=s), start


def play(policy: Any, eps: list[Episode], jobs: list[Job], max_steps: int, record: list[int],
         on_step: Callable[[], None] | None = None) -> tuple[list[int], list[bool], dict[int, list], dict[int, list]]:
    """Episodes in lockstep until each succeeds (info["success"]) or max_steps pass: (steps, success) of each, and
    for the episodes in `record` the frame of every step (before its action) and the motion System 1 followed then
    (None for a policy without one). on_step: called after each control step."""
    policy.reset(eps)
    running, steps, success = list(range(len(jobs))), [0] * len(jobs), [False] * len(jobs)
    frames: dict[int, list] = {i: [] for i in record}
    flows: dict[int, list] = {i: [] for i in frames}
    for t in range(max_steps):
        live = [eps[i] for i in running]
        for ep in live:
            ep.t, ep.frame = t, None
        actions = np.asarray(policy.act(live), np.float32)
        for i, ep, action in zip(list(running), live, actions, strict=True):
            if not np.all(np.isfinite(action)):
                job = jobs[i]
                raise RuntimeError(f"{job.policy} on {job.task}/{job.camera}/{job.seed}: non-finite action at "
                                   f"step {t}")
            if i in frames:
                frames[i].append(ep.rgb())
                flows[i].append(ep.flow)
            ep.obs, _, done, _ = ep.menv.step(np.clip(action, -1, 1))
            steps[i] = t + 1
            if done:
                success[i] = True
                running.remove(i)
        if on_step is not None:
            on_step()
        if not running:
            break
    return steps, success, frames, flows


def run_batch(jobs: list[Job]) -> list[dict[str, Any]]:
    """Episodes of one policy in lockstep, each from the start fixed by its (task, camera, seed): one batched
    model call per step for all that are still running (the per-episode generators keep every episode
    independent of its batch)."""
    setup = _worker["setup"]
    policy = make_policy(jobs[0].policy, setup)
    started = [start_episode(job, setup) for job in jobs]
    eps, starts = [ep for ep, _ in started], [start for _, start in started]
    t0 = time.perf_counter()
    steps, success, frames, flows = play(policy, eps, jobs, setup.cfg.max_steps,
                                         [i for i, job in enumerate(jobs) if job.video])
    for i in frames:
        job = jobs[i]
        write_rollout_video(Path(setup.video_dir) / f"{job.policy}__{job.task}__{job.camera}__{job.seed}.mp4",
                            frames[i], flows[i], success[i])
    seconds = (time.perf_counter() - t0) / len(jobs)
    return [{"policy": j.policy, "task": j.task, "camera": j.camera, "seed": j.seed, "start": starts[i],
             "success": success[i], "steps": steps[i], "seconds": seconds} for i, j in enumerate(jobs)]


def local_policy(name: str, setup: Setup, device: str | torch.device = "cpu") -> Any:
    """make_policy for episodes in this process (`langvideo rollout`), which is set up as a worker (_init: one
    thread, so the CPU numerics are the stage's); its System 2 on `device`, where the DDIM calls run (System 1,
    BC-Scratch and the simulator stay on the CPU, as in the stage)."""
    _init(setup)
    for folder in model_folders(parse_policy(name)):
        if folder.startswith("system2"):
            _model(folder).to(device)
    return make_policy(name, setup)


def jobs_for(cfg: EvalMetaWorldConfig, tasks: list[str], seeds: list[int]) -> list[list[Job]]:
    """Batches of at most cfg.batch_episodes episodes of one policy, in a fixed order (not the workers'), each row
    on the first cfg.row_seeds(row) of `seeds`. A batch
    takes every n-th episode, so each holds the same mix of tasks and the workers finish together; the bounds
    (expert, random), which render nothing, go last and fill the gaps."""
    batches, bounds = [], []
    for policy in cfg.policies:
        jobs, n = [], 0
        for task in tasks:
            for camera in cfg.cameras:
                for seed in seeds[:cfg.row_seeds(policy)]:
                    video = policy.startswith("ltm") and n < cfg.videos
                    n += video
                    jobs.append(Job(policy, task, camera, seed, video))
        count = -(-len(jobs) // cfg.batch_episodes) if cfg.batch_episodes else min(cfg.workers, len(jobs))
        (bounds if parse_policy(policy).base in ("expert", "random") else batches).extend(
            jobs[i::count] for i in range(count))
    return batches + bounds


def summarise(cfg: EvalMetaWorldConfig, tasks: list[str], seeds: list[int],
              results: list[dict[str, Any]]) -> dict[str, Any]:
    policies = {}
    for policy in cfg.policies:
        rows = [r for r in results if r["policy"] == policy]
        overall, ci95 = interval95([float(r["success"]) for r in rows])
        policies[policy] = {
            "overall": overall, "ci95": ci95, "episodes": len(rows), "seeds": cfg.row_seeds(policy),
            "tasks": {t: float(np.mean([r["success"] for r in rows if r["task"] == t])) for t in tasks},
            "cameras": {c: float(np.mean([r["success"] for r in rows if r["camera"] == c])) for c in cfg.cameras},
            "mean_steps": float(np.mean([r["steps"] for r in rows])),
        }
    # every (task, camera, seed) began from one simulator state whichever policy ran it (the digest of the state the
    # env reset to, not the job's key): rows with fewer seeds share the first starts of the others
    digests: dict[tuple[str, str, int], set[str]] = {}
    for r in results:
        digests.setdefault((r["task"], r["camera"], r["seed"]), set()).add(r["start"])
    same = all(len(d) == 1 for d in digests.values())
    return {"protocol": {"split": cfg.split, "tasks": tasks, "cameras": list(cfg.cameras), "seeds": seeds,
                         "max_steps": cfg.max_steps, "same_starts": same},
            "policies": policies}


def run_eval_metaworld(cfg: EvalMetaWorldConfig, demo_tasks: list[str], eval_seeds: list[int], resolution: int,
                       period: int, estimator: str, model_dir: Path, flow_model_dir: Path, reports_dir: Path,
                       text_spec: str = "minilm", k: int = 8, flow_pretrained: str | None = None,
                       flow_updates: int = 12) -> dict[str, Any]:
    """Stage entry point: reports/metaworld.{json,md} and rollout videos under reports/plots/metaworld/."""
    start = time.perf_counter()
    tasks = list(cfg.tasks or demo_tasks)
    for task in tasks:
        mw.check_task(task, "eval_metaworld.tasks")
    for camera in cfg.cameras:
        mw.check_camera(camera, "eval_metaworld.cameras")
    if cfg.most_seeds() > len(eval_seeds):
        where = "eval_metaworld.val_seeds" if cfg.split == "val" else "demos.eval_seeds"
        raise ConfigError(f"eval_metaworld asks for {cfg.most_seeds()} seeds a task and camera, {where} (split "
                          f"{cfg.split}) holds {len(eval_seeds)}; widen {where} or lower eval_metaworld.seeds")
    seeds = eval_seeds[:cfg.most_seeds()]
    for name in cfg.policies:  # every model a row needs, before any worker starts
        row = parse_policy(name)
        for folder in model_folders(row):
            if not (Path(model_dir) / folder).is_dir():
                hint = f"; add {row.demos} to langtomo.demo_counts" if row.demos is not None else \
                    "; set langtomo.same_freq: true" if folder == "system1_same_freq" else \
                    "; set langtomo.system1.also_fit_other: true (the row names the other flow_source)" \
                    if row.fit is not None else \
                    "; it needs demos.pretrain videos and langtomo.system2.pretrain_only false" \
                    if folder == "system2_pretrain" else ""
                raise ConfigError(f"eval_metaworld.policies: {name} needs {Path(model_dir) / folder}, which does "
                                  f"not exist; run `dvc repro langtomo`{hint}")
    encoder = load_encoder(text_spec)
    emb = encoder.encode([mw.INSTRUCTIONS[t] for t in tasks]).astype(np.float32)
    video_dir = reports_dir / "plots" / "metaworld"
    check_replaceable(video_dir, "eval_metaworld")  # before any episode runs
    # the workers run on the CPU; auto: bf16 only where it runs natively (reports byte-identical per CPU kind)
    precision = precision_info(torch.device("cpu"), bf16=cfg.bf16)
    cfg = cfg.model_copy(update={"bf16": precision["bf16"]["bf16"]["ran"]})
    batches = jobs_for(cfg, tasks, seeds)
    results: list[dict[str, Any]] = []
    with atomic_dir(video_dir, "eval_metaworld") as partial:  # videos and the sweep plot, replaced whole
        setup = Setup(cfg, str(model_dir), str(flow_model_dir), estimator, resolution, period, k,
                      {t: e.tolist() for t, e in zip(tasks, emb, strict=True)}, str(partial), flow_pretrained,
                      flow_updates)
        ctx = mp.get_context("spawn")  # no fork after an OpenGL context exists (docs/design.md §3)
        with ProcessPoolExecutor(min(cfg.workers, len(batches)), mp_context=ctx, initializer=_init,
                                 initargs=(setup,)) as pool, tqdm(total=sum(map(len, batches)),
                                                                  desc="eval_metaworld", unit="episode") as bar:
            for rows in pool.map(run_batch, batches):  # batch order: outputs do not depend on which worker ran what
                results += rows
                bar.update(len(rows))
        axes = (("policy", list(cfg.policies)), ("task", tasks), ("camera", list(cfg.cameras)), ("seed", seeds))
        results.sort(key=lambda r: [values.index(r[k]) for k, values in axes])  # policy, task, camera, seed
        metrics = summarise(cfg, tasks, seeds, results)
        metrics["protocol"]["bf16"] = cfg.bf16  # precision changes results: the report says which ran
        write_demo_sweep_plot(partial / "success_vs_demos.png", metrics["policies"], list(cfg.cameras))
    metrics["episodes"] = [{k: r[k] for k in ("policy", "task", "camera", "seed", "start", "success", "steps")}
                           for r in results]
    seconds = time.perf_counter() - start
    per_policy = {p: round(sum(r["seconds"] for r in results if r["policy"] == p), 1) for p in cfg.policies}
    write_report(reports_dir, "metaworld", metrics, metaworld_markdown(metrics))
    overall = {p: v["overall"] for p, v in metrics["policies"].items()}
    outcomes = metaworld_outcomes(metrics)  # per-episode success of every claim's arms, paired by start
    write_outcomes(outcomes_path(reports_dir, "eval_metaworld"), outcomes)
    claims, gates = metaworld_claims(metrics, outcomes), metaworld_gates(metrics, outcomes)
    write_report(reports_dir, "eval_metaworld", {"protocol": metrics["protocol"], "overall": overall, "claims": claims,
                                                 **({"gates": gates} if gates else {})},
                 eval_metaworld_markdown(overall, claims, gates),
                 timings={"precision": precision, "seconds": round(seconds, 2), "episode_seconds_by_policy": per_policy,
                          "workers": cfg.workers})
    print("eval_metaworld: " + ", ".join(f"{p} {v['overall']:.2f}" for p, v in metrics["policies"].items())
          + f" over {len(results) // len(cfg.policies)} episodes each; {seconds:.0f} s")
    return metrics

