"""Per-item outcome tables: reports/outcomes/<stage>.parquet, one row per (claim, arm, seed, item), from which every
claim of the stage's report is computed (pipeline/report/claims.py) and `langvideo claims --audit` recomputes it.

Columns (docs/design.md §7):
    claim    the claim's id
    arm      "treatment", "control", or the name of a trivial predictor scored on the same items
    seed     the training seed of the model that produced the row; -1 for an arm without one (a trivial predictor,
             a seed-free baseline); an evaluation start's seed belongs in item and cluster
    item     a stable id of the scored item (e.g. "v00012/What is the red circle doing?", "door-open-v3/corner/7")
    cluster  the independent unit the item belongs to (the video, the start (task, seed), the episode)
    stratum  the bootstrap's stratum (the MetaWorld task), "" for none
    value    the item's score: 1/0 correct (or a tie's expected accuracy), IoU, EPE px, success
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from pipeline.errors import ArtifactError
from pipeline.io.atomic import atomic_path

COLUMNS = ("claim", "arm", "seed", "item", "cluster", "stratum", "value")
TREATMENT, CONTROL = "treatment", "control"
NO_SEED = -1


def outcomes_path(reports_dir: str | Path, stage: str) -> Path:
    """Where a stage's outcome table lives: <reports>/outcomes/<stage>.parquet."""
    return Path(reports_dir) / "outcomes" / f"{stage}.parquet"


def outcome_rows(claim: str, arm: str, items: Sequence[str], values: Sequence[float], *, seed: int = NO_SEED,
                 clusters: Sequence[str] | None = None, strata: Sequence[str] | str = "") -> pd.DataFrame:
    """The rows of one arm of one claim at one seed: `items[i]` scored `values[i]`, in cluster `clusters[i]` (default:
    each item its own cluster) and stratum `strata[i]` (or one stratum for all)."""
    n = len(items)
    clusters = list(items) if clusters is None else list(clusters)
    strata = [strata] * n if isinstance(strata, str) else list(strata)
    if not (len(values) == len(clusters) == len(strata) == n):
        raise ValueError(f"claim {claim}, arm {arm}: {n} items but {len(values)} values, {len(clusters)} clusters, "
                         f"{len(strata)} strata")
    return pd.DataFrame({"claim": [claim] * n, "arm": [arm] * n, "seed": np.full(n, seed, dtype=np.int64),
                         "item": list(map(str, items)), "cluster": list(map(str, clusters)),
                         "stratum": list(map(str, strata)), "value": np.asarray(values, dtype=np.float64)})


def concat_outcomes(frames: Iterable[pd.DataFrame]) -> pd.DataFrame:
    """One table from many arms' rows (an empty table with the columns when there are none)."""
    frames = [f for f in frames if len(f)]
    if not frames:
        return pd.DataFrame({c: pd.Series(dtype="int64" if c == "seed" else "float64" if c == "value" else "object")
                             for c in COLUMNS})
    return pd.concat(frames, ignore_index=True)[list(COLUMNS)]


def _validate(frame: pd.DataFrame, where: str) -> pd.DataFrame:
    missing = [c for c in COLUMNS if c not in frame.columns]
    if missing:
        raise ArtifactError(f"{where}: outcome table lacks column(s) {', '.join(missing)} (needs "
                            f"{', '.join(COLUMNS)}); rerun the stage that writes it")
    frame = frame[list(COLUMNS)].copy()
    frame["seed"] = frame["seed"].astype("int64")
    frame["value"] = frame["value"].astype("float64")
    for c in ("claim", "arm", "item", "cluster", "stratum"):
        frame[c] = frame[c].astype(str)
    if not np.isfinite(frame["value"].to_numpy()).all():
        bad = frame[~np.isfinite(frame["value"].to_numpy())].iloc[0]
        raise ArtifactError(f"{where}: claim {bad['claim']}, arm {bad['arm']}, item {bad['item']} has value "
                            f"{bad['value']}; every outcome is a finite score, rerun the stage that writes it")
    dup = frame.duplicated(["claim", "arm", "seed", "item"])
    if dup.any():
        bad = frame[dup].iloc[0]
        raise ArtifactError(f"{where}: claim {bad['claim']}, arm {bad['arm']}, seed {bad['seed']} scores item "
                            f"{bad['item']} twice; an item is scored once per arm and seed")
    return frame


def write_outcomes(path: str | Path, frame: pd.DataFrame) -> None:
    """Validate and write the table atomically, rows sorted, so identical outcomes give identical bytes."""
    frame = _validate(frame, str(path)).sort_values(["claim", "arm", "seed", "item"], kind="stable")
    with atomic_path(path) as tmp:
        frame.reset_index(drop=True).to_parquet(tmp, index=False, engine="pyarrow", compression="zstd")


def read_outcomes(path: str | Path) -> pd.DataFrame:
    """The validated table at path; one clear error when it is missing or malformed."""
    path = Path(path)
    if not path.is_file():
        raise ArtifactError(f"{path}: outcome table not found; rerun the stage that writes it (dvc repro)")
    try:
        frame = pd.read_parquet(path, engine="pyarrow")
    except Exception as exc:  # pyarrow raises several types for a corrupt file
        raise ArtifactError(f"{path}: not a readable Parquet file ({exc}); rerun the stage that writes it") from None
    return _validate(frame, str(path))
