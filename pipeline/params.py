"""Every section of params.yaml in one model, for tools (`langvideo tier-args`) and tests; a stage reads its
own `<Stage>Params` instead (pipeline/config.py), so this file is a dependency of no stage."""

from __future__ import annotations

from pathlib import Path

from pipeline.boxes.params import BoxesConfig
from pipeline.concepts.params import ConceptsConfig
from pipeline.config import Deterministic, Device, Seed, StageParams, load_params
from pipeline.data.demos_params import DemosConfig
from pipeline.data.world_params import WorldConfig
from pipeline.flow.params import FlowConfig
from pipeline.itp.params import ITPConfig
from pipeline.langtomo.eval_params import EvalMetaWorldConfig
from pipeline.langtomo.params import LangToMoConfig
from pipeline.locvlm.params import LocVLMConfig
from pipeline.lss.params import LSSConfig
from pipeline.mvu.params import MVUConfig


class Params(StageParams):
    seed: Seed = 0
    device: Device = "auto"
    deterministic: Deterministic = True
    world: WorldConfig = WorldConfig()
    demos: DemosConfig = DemosConfig()
    flow: FlowConfig = FlowConfig()
    boxes: BoxesConfig = BoxesConfig()
    concepts: ConceptsConfig = ConceptsConfig()
    itp: ITPConfig = ITPConfig()
    lss: LSSConfig = LSSConfig()
    locvlm: LocVLMConfig = LocVLMConfig()
    mvu: MVUConfig = MVUConfig()
    langtomo: LangToMoConfig = LangToMoConfig()
    eval_metaworld: EvalMetaWorldConfig = EvalMetaWorldConfig()


def load_all_params(path: str | Path = "params.yaml", overrides: str | Path | None = None) -> Params:
    """Every section of params.yaml, validated (optionally merged with a tier file)."""
    return load_params(path, Params, overrides)
