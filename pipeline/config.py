"""Typed params, the shared part: the section base, the top-level keys and the YAML loader (docs/design.md §7).

Each package owns its section in its own params module (pipeline/data/world_params.py, pipeline/flow/params.py,
…). A stage validates the top-level keys and its own sections only, through its `<Stage>Params` model, so a
stage imports (and DVC tracks) only its own params code; pipeline/params.py combines every section for tools.
Unknown keys are errors that name the key, the file and the allowed keys.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, TypeVar

import yaml
from pydantic import AfterValidator, BaseModel, ConfigDict, Field, ValidationError, model_validator

from pipeline.errors import ConfigError

# every top-level key params.yaml may hold: the shared scalars and one section per stage group of the DAG
# (docs/design.md §1); fixed here once, so adding a stage's section never edits (and invalidates) this file
COMMON_KEYS = ("seed", "device", "deterministic")
SECTION_NAMES = ("world", "demos", "flow", "boxes", "concepts", "itp", "lss", "locvlm", "mvu", "langtomo",
                 "eval_metaworld")
TOP_LEVEL_KEYS = (*COMMON_KEYS, *SECTION_NAMES)


class Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class SeedRange(Section):
    """Half-open range of integer seeds [start, stop)."""

    start: int = Field(ge=0)
    stop: int = Field(gt=0)

    @model_validator(mode="after")
    def _ordered(self) -> SeedRange:
        if self.stop <= self.start:
            raise ValueError(f"stop ({self.stop}) must be greater than start ({self.start})")
        return self

    def seeds(self) -> list[int]:
        return list(range(self.start, self.stop))


def _device_name(name: str) -> str:
    if name in ("auto", "cpu", "cuda") or (name.startswith("cuda:") and name[5:].isdigit()):
        return name
    raise ValueError("must be auto, cpu, cuda or cuda:N")


# the top-level scalars, as field types that each stage's params model declares when it reads them
Seed = Annotated[int, Field(ge=0, description="the one seed every stage derives its RNG from")]
Device = Annotated[str, AfterValidator(_device_name),
                   Field(description="torch device of training and inference: auto (CUDA when present), cpu, "
                                     "cuda or cuda:N")]
Deterministic = Annotated[bool, Field(description="torch deterministic algorithms (byte-identical outputs "
                                                  "on CPU)")]


class StageParams(Section):
    """Base of a stage's params model: the top-level keys it reads and its sections, nothing else."""


P = TypeVar("P", bound=BaseModel)


def _allowed_keys(model: type[BaseModel], loc: tuple[Any, ...]) -> list[str]:
    """Field names of the sub-model that `loc` (minus its last element) points into."""
    for part in loc[:-1]:
        field = model.model_fields.get(str(part))
        ann = field.annotation if field else None
        if not (isinstance(ann, type) and issubclass(ann, BaseModel)):
            return []
        model = ann
    return sorted(model.model_fields)


def _describe(err: ValidationError, model: type[BaseModel], source: str) -> str:
    first = err.errors()[0]
    loc = tuple(first["loc"])
    key = ".".join(str(p) for p in loc) or "<root>"
    if first["type"] == "extra_forbidden":
        allowed = ", ".join(_allowed_keys(model, loc))
        return f"{source}: unknown key '{key}'; allowed keys here: {allowed}"
    return f"{source}: bad value for '{key}': {first['msg']} (got {first.get('input')!r})"


def merge(base: dict[str, Any], override: dict[str, Any]) -> dict[str, Any]:
    """Recursive dict merge; override wins."""
    out = dict(base)
    for k, v in override.items():
        out[k] = merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def read_yaml(path: str | Path) -> dict[str, Any]:
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: params file not found; run from the repository root or pass --params")
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML ({exc.__class__.__name__}); fix the syntax") from exc
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: top level must be a mapping of sections")
    return data


def parse_params(data: dict[str, Any], model: type[P], source: str = "params.yaml") -> P:
    """Validate the top-level keys against TOP_LEVEL_KEYS and the keys `model` reads against it."""
    unknown = sorted(set(data) - set(TOP_LEVEL_KEYS))
    if unknown:
        raise ConfigError(f"{source}: unknown key '{unknown[0]}'; allowed keys here: "
                          f"{', '.join(sorted(TOP_LEVEL_KEYS))}")
    mine = {k: v for k, v in data.items() if k in model.model_fields}  # other stages validate their own
    try:
        return model.model_validate(mine)
    except ValidationError as exc:
        raise ConfigError(_describe(exc, model, source)) from None


def load_params(path: str | Path, model: type[P], overrides: str | Path | None = None) -> P:
    """Read and validate params.yaml for `model` (a stage's params model, or pipeline.params.Params for every
    section), optionally merged with a tier file such as configs/quality.yaml."""
    data = read_yaml(path)
    source = str(path)
    if overrides is not None:
        extra = read_yaml(overrides)
        parse_params(merge(data, extra), model, str(overrides))  # name the override file on its own errors
        data, source = merge(data, extra), f"{path} + {overrides}"
    return parse_params(data, model, source)


def flatten(data: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """{'a': {'b': 1}} -> {'a.b': 1}; lists stay values (as `dvc exp run -S` expects)."""
    out: dict[str, Any] = {}
    for k, v in data.items():
        key = f"{prefix}{k}"
        out.update(flatten(v, key + ".") if isinstance(v, dict) else {key: v})
    return out
