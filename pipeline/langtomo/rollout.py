"""One closed-loop MetaWorld episode (`langvideo rollout`) through stage eval_metaworld's own code: the start fixed
by (task, camera, seed) as in the stage (evaluate.start_episode), its policy built as a worker builds it
(evaluate.local_policy) and played by evaluate.play, with the user's instruction; every frame kept with the motion
System 1 followed, drawn as the stage's rollout videos draw it (videos.write_rollout_video)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from pipeline.data import metaworld as mw
from pipeline.errors import ArtifactError, ConfigError, one_line
from pipeline.langtomo.eval_params import EvalMetaWorldParams, parse_policy
from pipeline.langtomo.evaluate import Job, Setup, local_policy, model_folders, play, start_episode
from pipeline.langtomo.modeling_policy import CONFIG as POLICY_CONFIG
from pipeline.langtomo.modeling_policy import WEIGHTS
from pipeline.langtomo.modeling_system2 import CONFIG as SYSTEM2_CONFIG
from pipeline.langtomo.videos import write_rollout_video
from pipeline.train.device import resolve_bf16

POLICIES = ("ltm_s", "ltm_h", "bc_scratch")  # §6.3.1: LTM-S, LTM-H (both forecast with System 2), BC-Scratch


def check_policy(policy: str) -> str:
    """`policy` if the command runs it, else a one-line error naming the ones it does."""
    if policy not in POLICIES:
        raise ConfigError(f"--policy: unknown policy '{policy}'; allowed: {', '.join(POLICIES)}")
    return policy


def _config(path: Path, keys: tuple[str, ...]) -> dict[str, Any]:
    """A model folder's JSON config holding `keys`, or a one-line error."""
    try:
        cfg = json.loads(path.read_text())
        return {k: cfg[k] for k in keys}
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ArtifactError(f"{path}: not a readable model config ({one_line(exc)}); run `dvc repro langtomo`") \
            from None


def check_models(model_dir: Path, policy: str, resolution: int) -> dict[str, int]:
    """The folders `policy` loads from stage langtomo's models folder, checked before anything loads: each there
    and of its kind, the pixel policy fitted on frames of the params' demos.resolution. Returns the instruction
    embedding size each folder that takes one expects."""
    model_dir = Path(model_dir)
    if not model_dir.is_dir():
        raise ArtifactError(f"{model_dir}: no such folder; give stage langtomo's models folder (`make repro` writes "
                            "models/langtomo) or a paper-tier one")
    if (model_dir / SYSTEM2_CONFIG).is_file() or (model_dir / POLICY_CONFIG).is_file():
        raise ArtifactError(f"{model_dir}: is one model's folder; --model takes stage langtomo's models folder "
                            "(models/langtomo, holding system2/, system1/ and bc_scratch/)")
    dims = {}
    for folder in model_folders(parse_policy(policy)):
        path = model_dir / folder
        files = (SYSTEM2_CONFIG, "unet") if folder.startswith("system2") else (POLICY_CONFIG, WEIGHTS)
        if not all((path / f).exists() for f in files):
            raise ArtifactError(f"{model_dir}: no {folder}/ ({' and '.join(files)}), which --policy {policy} needs; "
                                "give stage langtomo's models folder (models/langtomo) or run `dvc repro langtomo`")
        if folder.startswith("system2"):
            dims[folder] = int(_config(path / SYSTEM2_CONFIG, ("text_dim",))["text_dim"])
            continue
        cfg = _config(path / POLICY_CONFIG, ("image_size", "text_dim"))
        if int(cfg["image_size"]) != resolution:
            raise ConfigError(f"{path}: fitted on {cfg['image_size']}² frames, the params' demos.resolution is "
                              f"{resolution}; give the --params of the run that trained it")
        if cfg["text_dim"]:
            dims[folder] = int(cfg["text_dim"])
    return dims


def rollout_setup(p: EvalMetaWorldParams, model_dir: Path, task: str, instruction: np.ndarray,
                  max_steps: int) -> Setup:
    """The stage's worker setup (run_eval_metaworld's) for one task with the given instruction embedding (D,):
    its period, flow offset, frame size and bf16 as the stage resolves them on the CPU."""
    cfg = p.eval_metaworld.model_copy(update={"max_steps": max_steps,
                                              "bf16": resolve_bf16(p.eval_metaworld.bf16, torch.device("cpu"))})
    k = p.flow.demos.offset
    return Setup(cfg, str(model_dir), "", "exact", p.demos.resolution, p.langtomo.period(k), k,
                 {task: np.asarray(instruction, np.float32).tolist()}, "")


def run_rollout(setup: Setup, policy: str, task: str, camera: str, seed: int,
                device: str | torch.device = "cpu") -> dict[str, Any]:
    """One episode: success (info["success"] within cfg.max_steps), steps, and its frames (steps + 1: the frame
    of every step before its action, then the last state) with the motion System 1 followed at each (None for
    BC-Scratch)."""
    job = Job(policy, task, camera, seed, True)
    agent = local_policy(policy, setup, device)
    try:
        ep, _ = start_episode(job, setup)
        with tqdm(total=setup.cfg.max_steps, desc=f"rollout {policy}", unit="step") as bar:
            steps, success, frames, flows = play(agent, [ep], [job], setup.cfg.max_steps, [0], bar.update)
        last = mw.render_rgb(ep.menv)
    finally:
        mw.close_renderer()  # while OpenGL is up: this process's exit would free it after EGL has gone
    return {"success": success[0], "steps": steps[0], "frames": [*frames[0], last], "flows": [*flows[0], ep.flow]}


def write_video(path: Path, episode: dict[str, Any]) -> None:
    """Every frame of the episode, its motion drawn as arrows, at 10 frames/s; the last says success or failure."""
    write_rollout_video(path, episode["frames"], episode["flows"], episode["success"], stride=1)
