"""params.yaml validation: unknown keys and bad values fail with the key, the file and the allowed keys."""

import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from pipeline.config import flatten, merge
from pipeline.errors import ConfigError
from pipeline.params import Params, load_all_params


def test_repo_params_are_valid(root: Path) -> None:
    params = load_all_params(root / "params.yaml")
    assert isinstance(params, Params)
    assert set(params.demos.train_seeds.seeds()).isdisjoint(params.demos.eval_seeds.seeds())


def _write(tmp_path: Path, data: dict) -> Path:
    path = tmp_path / "params.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def test_unknown_key_names_key_file_and_allowed_keys(tmp_path: Path) -> None:
    path = _write(tmp_path, {"world": {"num_vidoes": 3}})
    with pytest.raises(ConfigError) as exc:
        load_all_params(path)
    msg = str(exc.value)
    assert "world.num_vidoes" in msg and str(path) in msg
    assert "num_videos" in msg and "num_frames" in msg  # the allowed keys of that section


def test_unknown_nested_and_top_level_keys(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"flow\.train\.stepz.*allowed keys here: .*steps"):
        load_all_params(_write(tmp_path, {"flow": {"train": {"stepz": 3}}}))
    with pytest.raises(ConfigError, match=r"unknown key 'wrold'.*demos.*world"):
        load_all_params(_write(tmp_path, {"wrold": {}}))


def test_wrong_type_and_overlapping_seeds(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"world\.size"):
        load_all_params(_write(tmp_path, {"world": {"size": "big"}}))
    overlap = {"demos": {"train_seeds": {"start": 0, "stop": 10}, "eval_seeds": {"start": 5, "stop": 20}}}
    with pytest.raises(ConfigError, match="overlap"):
        load_all_params(_write(tmp_path, overlap))
    held_out = {"demos": {"train_seeds": {"start": 0, "stop": 150}}}  # reaches val_seeds 100..101
    with pytest.raises(ConfigError, match="train_seeds 0..150 and val_seeds 100..101 overlap"):
        load_all_params(_write(tmp_path, held_out))


def test_tier_overrides_merge_and_validate(root: Path, tmp_path: Path) -> None:
    quality = load_all_params(root / "params.yaml", root / "configs" / "quality.yaml")
    assert quality != load_all_params(root / "params.yaml")
    paper = load_all_params(root / "params.yaml", root / "configs" / "paper.yaml")
    assert paper.demos.cameras == ["corner", "corner2", "corner3"] and paper.demos.eval_seeds.seeds() == list(range(25))
    bad = tmp_path / "tier.yaml"
    bad.write_text("flow: {speed: 3}\n")
    with pytest.raises(ConfigError, match=rf"{bad}.*flow\.speed"):
        load_all_params(root / "params.yaml", bad)


@pytest.mark.parametrize("tier", ["quality", "paper"])
def test_tier_args_applied_by_dvc_give_the_merged_params(root: Path, tmp_path: Path, tier: str) -> None:
    """`make quality` hands tier-args to `dvc exp run` through xargs: DVC's own override parser must turn
    params.yaml into exactly the params that load_params merges (keys absent from params.yaml included)."""
    from dvc.utils.hydra import apply_overrides

    tier_file = root / "configs" / f"{tier}.yaml"
    proc = subprocess.run([sys.executable, "-m", "pipeline", "tier-args", str(tier_file)], cwd=root,
                          capture_output=True, text=True, check=True)
    words = shlex.split(proc.stdout)  # what xargs passes on
    assert words[0::2] == ["-S"] * (len(words) // 2)
    params = tmp_path / "params.yaml"
    shutil.copy(root / "params.yaml", params)
    apply_overrides(params, words[1::2])
    assert load_all_params(params) == load_all_params(root / "params.yaml", tier_file)


def test_merge_and_flatten() -> None:
    assert merge({"a": {"b": 1, "c": 2}}, {"a": {"b": 3}}) == {"a": {"b": 3, "c": 2}}
    assert flatten({"a": {"b": 1, "l": [1, 2]}, "s": 0}) == {"a.b": 1, "a.l": [1, 2], "s": 0}


def test_cli_rejects_unknown_key_with_one_line(tmp_path: Path) -> None:
    path = _write(tmp_path, {"world": {"num_vidoes": 3}})
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "pipeline", "world", "--params", str(path), "--out", str(out),
                           "--reports", str(tmp_path / "reports")], capture_output=True, text=True)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:") and "num_vidoes" in lines[0]
    assert not out.exists()


def test_cli_help_lists_every_stage() -> None:
    proc = subprocess.run([sys.executable, "-m", "pipeline", "--help"], capture_output=True, text=True)
    assert proc.returncode == 0
    for stage in ("world", "demos", "flow"):
        assert stage in proc.stdout
        sub = subprocess.run([sys.executable, "-m", "pipeline", stage, "--help"], capture_output=True, text=True)
        assert sub.returncode == 0 and "--params" in sub.stdout


def test_tier_args_of_one_stage_group_touch_only_its_sections(root: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from pipeline.errors import LangvideoError
    from pipeline.tiers import tier_args

    monkeypatch.chdir(root)
    words = tier_args(root / "configs" / "quality.yaml", root / "params.yaml", stages=["concepts", "itp", "lss"])
    import shlex

    keys = {w.split("=")[0].removeprefix("++") for w in shlex.split(words) if w != "-S"}  # as xargs reads them
    assert keys and all(k.split(".")[0] in {"itp", "lss"} for k in keys), keys  # quality sets no concepts key
    assert not any(k.startswith(("flow.", "world.", "demos.")) for k in keys)
    with pytest.raises(LangvideoError, match="unknown stage"):
        tier_args(root / "configs" / "quality.yaml", root / "params.yaml", stages=["lsss"])


def test_set_words_go_on_top_of_the_tier_and_are_checked(root: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """`make quality SET="…"`: a stated subset on top of the tier, inside STAGES, validated like the tier."""
    import shlex

    from pipeline.errors import LangvideoError
    from pipeline.tiers import tier_args

    monkeypatch.chdir(root)
    quality, params = root / "configs" / "quality.yaml", root / "params.yaml"
    stages = ["demos", "langtomo", "eval_metaworld"]
    words = shlex.split(tier_args(quality, params, stages=stages,
                                  sets=["eval_metaworld.cameras=[corner]", "eval_metaworld.seeds=2"]))
    values = dict(w.removeprefix("++").split("=", 1) for w in words if w != "-S")
    assert values["eval_metaworld.cameras"] == '["corner"]'  # the tier's three cameras replaced
    assert values["eval_metaworld.seeds"] == "2" and "langtomo.system1.cameras" in values  # the rest kept
    with pytest.raises(LangvideoError, match="outside STAGES"):
        tier_args(quality, params, stages=stages, sets=["lss.train.steps=5"])
    with pytest.raises(LangvideoError, match="not key=value"):
        tier_args(quality, params, stages=stages, sets=["eval_metaworld.seeds"])
    with pytest.raises(LangvideoError, match=r"configs/quality.yaml \+ SET: .*not in policies"):  # as the stage would
        tier_args(quality, params, stages=stages, sets=["eval_metaworld.policies=[expert,random]"])
    assert tier_args(quality, params, stages=stages, only=["eval_metaworld"]) == tier_args(quality, params, stages)
    with pytest.raises(LangvideoError, match="ONLY: .*must be stages of STAGES"):  # refused before the run
        tier_args(quality, params, stages=stages, only=["lss"])
