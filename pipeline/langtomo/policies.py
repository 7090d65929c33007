"""The policies of the closed-loop evaluation (§6.3.1): the scripted expert and a uniform random policy as
bounds, BC-Scratch, and LangToMo with System 2 every `sys1_steps` control steps feeding a learned (LTM-S) or a
hand-crafted (LTM-H) System 1 — or System 1 fed another motion source (oracle, zero, last observed motion)."""

from __future__ import annotations

import copy
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np
import torch

from pipeline.data import metaworld as mw
from pipeline.errors import ConfigError
from pipeline.flow.exact import exact_flow
from pipeline.langtomo.handcrafted import HandcraftedConfig, HandcraftedSystem1
from pipeline.langtomo.modeling_policy import ActionRegressor, flow_tensor, frame_tensor, ltm_s_input
from pipeline.langtomo.modeling_system2 import System2

PY_STATE = ("curr_path_length", "_prev_obs", "_last_stable_obs", "_did_see_sim_exception")  # besides the physics


@dataclass
class Snapshot:
    """What a flow between two moments needs: the frame, its depth and geom ids, every geom's pose, the camera."""

    rgb: np.ndarray
    depth: np.ndarray
    geom: np.ndarray
    poses: np.ndarray
    cam: np.ndarray
    K: np.ndarray

    @classmethod
    def take(cls, menv: mw.MetaWorldEnv) -> Snapshot:
        rgb, depth, _, geom = mw.render_with_geoms(menv)
        K, cam = mw.camera_matrices(menv)
        return cls(rgb, depth, geom, mw.geom_poses(menv.data), cam, K)


FlowFn = Callable[[Snapshot, Snapshot], np.ndarray]  # (H, W, 2) px from the first moment to the second


def exact_between(a: Snapshot, b: Snapshot) -> np.ndarray:
    """The simulator's exact flow a → b on a's pixels (the demos' estimator at the fixture: flow.demos)."""
    return exact_flow(a.depth, a.geom, a.poses, a.cam, b.depth, b.poses, b.cam, a.K)[0]


def save_state(menv: mw.MetaWorldEnv) -> tuple[np.ndarray, dict[str, Any]]:
    spec = mujoco.mjtState.mjSTATE_INTEGRATION
    buf = np.empty(mujoco.mj_stateSize(menv.model, spec))
    mujoco.mj_getState(menv.model, menv.data, buf, spec)
    return buf, {k: copy.deepcopy(getattr(menv.env, k)) for k in PY_STATE}


def restore_state(menv: mw.MetaWorldEnv, state: tuple[np.ndarray, dict[str, Any]]) -> None:
    buf, py = state
    mujoco.mj_setState(menv.model, menv.data, buf, mujoco.mjtState.mjSTATE_INTEGRATION)
    mujoco.mj_forward(menv.model, menv.data)
    for k, v in py.items():
        setattr(menv.env, k, copy.deepcopy(v))


@dataclass
class Episode:
    """One episode's context: the env, the current obs and step, the instruction embedding, its generators."""

    menv: mw.MetaWorldEnv
    obs: np.ndarray
    text: torch.Tensor  # (1, D)
    rng: np.random.Generator
    generator: torch.Generator
    k: int
    seed: int  # the start seed of (task, camera, seed): every random draw of the episode derives from it
    t: int = 0
    frame: np.ndarray | None = None  # the RGB frame of step t once a policy has rendered it
    flow: np.ndarray | None = None   # the motion System 1 follows now (for the videos)
    history: dict[str, Any] = field(default_factory=dict)

    def rgb(self) -> np.ndarray:
        if self.frame is None:
            self.frame = mw.render_rgb(self.menv)
        return self.frame


def to_tensor(frame: np.ndarray) -> torch.Tensor:
    """(1, 3, H, W): one frame as a batch of one."""
    return frame_tensor(frame)[None]


# --- motion sources: what System 1 is fed at a System 2 call, for a batch of episodes in lockstep ---------------

def system2_call(model: System2, frames: list[np.ndarray], lasts: list[np.ndarray] | None, text: torch.Tensor,
                 generators: list[torch.Generator], bf16: bool = False, steps: int | None = None
                 ) -> list[np.ndarray]:
    """One System 2 call (§6.2.2) on RGB frames (H, W, 3) uint8 of one square size: `lasts` None for a first call
    (the previous motion then per system2.first_prev), else each frame's last forecast (H, W, 2) px, reversed into
    the previous motion as expressed from the current frame (§6.5.2); text (B, D), one generator a frame; steps
    None: the model's ddim_steps -> the forecasts (H, W, 2) float32 px."""
    prev = None if lasts is None else -torch.stack([flow_tensor(x) for x in lasts])
    images = torch.cat([to_tensor(f) for f in frames])
    with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
        flow = model.predict(images, prev, text, generators, steps)
    return list(flow.float().cpu().permute(0, 2, 3, 1).numpy())


class System2Flow:
    """§6.2.2 inference: DDIM from noise; the first call with noise as the previous flow, later calls with the
    last forecast — reversed, since the previous motion is expressed from the current frame (§6.5.2). One
    batched call for every episode that asks at this step."""

    def __init__(self, model: System2, bf16: bool = False) -> None:
        self.model, self.bf16 = model, bf16

    def __call__(self, eps: list[Episode]) -> list[np.ndarray]:
        lasts = [ep.history.get("system2") for ep in eps]
        if any(last is None for last in lasts) and not all(last is None for last in lasts):
            return [f for ep in eps for f in self([ep])]  # first and later calls cannot share one batch
        out = system2_call(self.model, [ep.rgb() for ep in eps], None if lasts[0] is None else lasts,
                           torch.cat([ep.text for ep in eps]), [ep.generator for ep in eps], self.bf16)
        for ep, f in zip(eps, out, strict=True):
            ep.history["system2"] = f
        return out


class PerEpisode(ABC):
    """A motion source that looks at one episode at a time."""

    def __call__(self, eps: list[Episode]) -> list[np.ndarray]:
        return [self.one(ep) for ep in eps]

    def observe(self, ep: Episode) -> None:
        """Called every control step; a source that keeps history of the episode overrides it."""
        return None

    @abstractmethod
    def one(self, ep: Episode) -> np.ndarray:
        """The motion (H, W, 2) px System 1 follows from this episode's current frame."""


class OracleFlow(PerEpisode):
    """The flow of the expert's own next k frames from the same simulator state (copied, rolled, restored); fewer
    where the episode's step limit comes first."""

    def __init__(self, between: FlowFn) -> None:
        self.between = between

    def one(self, ep: Episode) -> np.ndarray:
        now = Snapshot.take(ep.menv)
        state, obs, expert = save_state(ep.menv), ep.obs, mw.expert(ep.menv.task)
        for _ in range(ep.k):
            if ep.menv.env.curr_path_length >= ep.menv.env.max_path_length:  # the env's last step: it truncates
                break
            obs, *_ = ep.menv.step(np.clip(expert.get_action(obs.copy()), -1, 1))
        later = Snapshot.take(ep.menv)
        restore_state(ep.menv, state)
        return self.between(now, later)


class ZeroFlow(PerEpisode):
    def one(self, ep: Episode) -> np.ndarray:
        return np.zeros((ep.menv.resolution, ep.menv.resolution, 2), np.float32)


class LastFlow(PerEpisode):
    """The last observed motion x_{i−k} → x_i, as the reversed flow x_i → x_{i−k} on the current frame; zero
    before k steps have passed. observe() keeps the snapshot of k steps before each planned call."""

    def __init__(self, between: FlowFn, period: int) -> None:
        self.between, self.period = between, period

    def observe(self, ep: Episode) -> None:
        if (ep.t + ep.k) % self.period == 0:
            ep.history["last_snapshot"] = Snapshot.take(ep.menv)

    def one(self, ep: Episode) -> np.ndarray:
        past = ep.history.get("last_snapshot")
        if past is None:
            return ZeroFlow().one(ep)
        return -self.between(Snapshot.take(ep.menv), past)


Source = System2Flow | PerEpisode


# --- policies: act(episodes) -> (E, 4) actions for the episodes still running, all at the same step -----------

class Expert:
    def reset(self, eps: list[Episode]) -> None:
        self.policies = {id(ep): mw.expert(ep.menv.task) for ep in eps}

    def act(self, eps: list[Episode]) -> np.ndarray:
        return np.stack([np.clip(self.policies[id(ep)].get_action(ep.obs.copy()), -1, 1) for ep in eps])


class Random:
    def reset(self, eps: list[Episode]) -> None:
        pass

    def act(self, eps: list[Episode]) -> np.ndarray:
        return np.stack([ep.rng.uniform(-1, 1, 4) for ep in eps])


class BCScratch:
    """Image + instruction → action every step (§6.3.1's BC-Scratch)."""

    def __init__(self, model: ActionRegressor, bf16: bool = False) -> None:
        self.model, self.bf16 = model, bf16

    def reset(self, eps: list[Episode]) -> None:
        pass

    @torch.no_grad()
    def act(self, eps: list[Episode]) -> np.ndarray:
        x = torch.cat([to_tensor(ep.rgb()) for ep in eps])
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=self.bf16):
            return self.model(x, torch.cat([ep.text for ep in eps])).float().numpy()


class LTMS:
    """eq 6.3: a_{i+j} = F(ŷ_{i,i+k}, x_i, x_{i+j}), i a multiple of `period`, j < period."""

    def __init__(self, model: ActionRegressor, source: Source, period: int, bf16: bool = False) -> None:
        self.model, self.source, self.period, self.bf16 = model, source, period, bf16

    def reset(self, eps: list[Episode]) -> None:
        pass

    @torch.no_grad()
    def act(self, eps: list[Episode]) -> np.ndarray:
        for ep in eps:
            if hasattr(self.source, "observe"):
                self.source.observe(ep)
        if eps[0].t % self.period == 0:
            for ep, flow in zip(eps, self.source(eps), strict=True):
                ep.flow = flow
                ep.history["x_i"] = to_tensor(ep.rgb())
                ep.history["y"] = flow_tensor(flow)[None]
        x = torch.cat([ltm_s_input(ep.history["x_i"], to_tensor(ep.rgb()), ep.history["y"]) for ep in eps])
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=self.bf16):
            return self.model(x).float().numpy()


class LTMSSameFreq:
    """Table 6.4 "Sys-1 & 2 same freq": at each System 2 call, System 1 decodes the next `period` actions at once
    from [x_i, x_i, ŷ] and plays them open loop until the next call."""

    def __init__(self, model: ActionRegressor, source: Source, period: int, bf16: bool = False) -> None:
        if model.config.get("actions", 1) != period:
            raise ConfigError(f"ltm_s_same_freq: the model decodes {model.config.get('actions', 1)} actions a call, "
                              f"langtomo.sys1_steps is {period}; rerun `dvc repro langtomo`")
        self.model, self.source, self.period, self.bf16 = model, source, period, bf16

    def reset(self, eps: list[Episode]) -> None:
        pass

    @torch.no_grad()
    def act(self, eps: list[Episode]) -> np.ndarray:
        for ep in eps:
            if hasattr(self.source, "observe"):
                self.source.observe(ep)
        if eps[0].t % self.period == 0:
            flows = self.source(eps)
            x = torch.cat([ltm_s_input(to_tensor(ep.rgb()), to_tensor(ep.rgb()), flow_tensor(f)[None])
                           for ep, f in zip(eps, flows, strict=True)])
            with torch.autocast("cpu", dtype=torch.bfloat16, enabled=self.bf16):
                chunks = self.model(x).float().numpy().reshape(len(eps), self.period, 4)
            for ep, flow, chunk in zip(eps, flows, chunks, strict=True):
                ep.flow, ep.history["chunk"] = flow, chunk
        return np.stack([ep.history["chunk"][ep.t % self.period] for ep in eps])


class LTMH:
    """System 2 every `period` steps (and when the hand has stalled) → the hand-crafted mapping of §6.5.5."""

    def __init__(self, cfg: HandcraftedConfig, source: Source, period: int) -> None:
        self.cfg, self.source, self.period = cfg, source, period

    def reset(self, eps: list[Episode]) -> None:
        self.mappings = {id(ep): HandcraftedSystem1(self.cfg, ep.seed) for ep in eps}
        for m in self.mappings.values():
            m.reset()

    def act(self, eps: list[Episode]) -> np.ndarray:
        for ep in eps:
            if hasattr(self.source, "observe"):
                self.source.observe(ep)
        due = [ep for ep in eps if ep.t % self.period == 0 or self.mappings[id(ep)].needs_replan()]
        if due:
            for ep, flow in zip(due, self.source(due), strict=True):
                ep.flow = flow
                _, depth, seg, _ = mw.render_with_geoms(ep.menv)
                K, cam = mw.camera_matrices(ep.menv)
                self.mappings[id(ep)].plan(flow, depth, seg, K, cam, ep.obs)
        return np.stack([self.mappings[id(ep)].act(ep.obs) for ep in eps])
