"""flow.pretrained: torchvision's RAFT from a local state_dict makes the demo flows (thesis §6.5.2)."""

from pathlib import Path

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from torchvision.models.optical_flow import raft_large, raft_small

from pipeline.errors import ArtifactError, ConfigError
from pipeline.flow.modeling_flow import RAFTFlow
from pipeline.flow.params import FlowConfig, FlowDemosConfig
from pipeline.flow.stage import _pretrained


def _frames(n: int, size: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Smooth random frames and the same frames panned by (2, 1) px: uint8 (n, size, size, 3) each."""
    rng = np.random.default_rng(seed)
    coarse = torch.from_numpy(rng.uniform(0, 255, (n, 3, size // 8, size // 8)).astype(np.float32))
    big = F.interpolate(coarse, size=(size + 4, size + 4), mode="bilinear", align_corners=False)
    a, b = big[:, :, 2:2 + size, 2:2 + size], big[:, :, 1:1 + size, :size]
    return tuple(x.round().clamp(0, 255).to(torch.uint8).permute(0, 2, 3, 1).numpy() for x in (a, b))


def _torchvision_flow(net: torch.nn.Module, f1: np.ndarray, f2: np.ndarray, updates: int, side: int) -> np.ndarray:
    """torchvision's own forward, called by hand: frames in [-1, 1], replicate-padded to side × side."""
    h, w = f1.shape[1:3]
    x1, x2 = (F.pad(torch.from_numpy(f).permute(0, 3, 1, 2).float() / 127.5 - 1.0, (0, side - w, 0, side - h),
                    mode="replicate") for f in (f1, f2))
    with torch.no_grad():
        flow = net.eval()(x1, x2, num_flow_updates=updates)[-1]
    return flow[:, :, :h, :w].permute(0, 2, 3, 1).numpy()


def _saved(tmp_path: Path, builder, seed: int) -> tuple[torch.nn.Module, Path]:
    torch.manual_seed(seed)
    net = builder(weights=None, progress=False)
    path = tmp_path / f"{builder.__name__}.pth"
    torch.save(net.state_dict(), path)
    return net, path


def test_raft_small_predict_reproduces_torchvision_with_padding(tmp_path: Path) -> None:
    net, path = _saved(tmp_path, raft_small, seed=0)
    model = RAFTFlow.from_torchvision(path, num_updates=4)
    assert model.config.preset == "small" and not model.config.convex_upsample and model.config.num_updates == 4
    f1, f2 = _frames(2, 72)  # 72 is no multiple of 8; 4 levels need 128 px: padded to 128, cropped back
    ours = model.predict(f1, f2)
    ref = _torchvision_flow(net, f1, f2, updates=4, side=128)
    assert ours.shape == (2, 72, 72, 2) and ours.dtype == np.float32
    assert np.abs(ref).max() > 0.1  # random weights still predict motion: the comparison means something
    np.testing.assert_allclose(ours, ref, atol=1e-4)


def test_raft_large_is_told_from_small_and_reproduced(tmp_path: Path) -> None:
    net, path = _saved(tmp_path, raft_large, seed=1)
    model = RAFTFlow.from_torchvision(path, num_updates=2)
    assert model.config.preset == "large" and model.config.convex_upsample and model.config.corr_radius == 4
    f1, f2 = _frames(1, 64, seed=1)
    np.testing.assert_allclose(model.predict(f1, f2), _torchvision_flow(net, f1, f2, updates=2, side=128), atol=1e-4)


def _bad_files(tmp_path: Path) -> list[tuple[Path, str]]:
    torch.manual_seed(0)
    short = raft_small(weights=None, progress=False).state_dict()
    short.pop("update_block.flow_head.conv2.bias")
    cases = {"missing.pth": (None, "not found"), "text.pth": (b"not a checkpoint", "not a torch.save file"),
             "list.pth": ([torch.zeros(2)], "holds a list"), "keys.pth": ({"conv.weight": torch.zeros(3)}, "neither"),
             "short.pth": (short, r"closest raft_small: missing \['update_block.flow_head.conv2.bias'\]")}
    out = []
    for name, (content, match) in cases.items():
        path = tmp_path / name
        if isinstance(content, bytes):
            path.write_bytes(content)
        elif content is not None:
            torch.save(content, path)
        out.append((path, match))
    return out


def test_bad_weight_files_raise_one_line_errors(tmp_path: Path) -> None:
    for path, match in _bad_files(tmp_path):
        with pytest.raises(ArtifactError, match=match) as exc:
            RAFTFlow.from_torchvision(path)
        message = str(exc.value)
        assert "\n" not in message and str(path) in message and "flow.pretrained" in message


def test_stage_loads_pretrained_for_raft_demo_flows_only(tmp_path: Path) -> None:
    assert _pretrained(FlowConfig()) == (None, None)
    _, path = _saved(tmp_path, raft_small, seed=0)
    model, weights = _pretrained(FlowConfig(pretrained=str(path), demos=FlowDemosConfig(estimator="raft")))
    assert isinstance(model, RAFTFlow) and model.config.num_updates == FlowConfig().model.num_updates
    assert weights["path"] == str(path) and weights["model"] == "torchvision raft_small"
    assert len(weights["sha256"]) == 64
    with pytest.raises(ConfigError, match="flow.pretrained is set but flow.demos.estimator is 'exact'") as exc:
        _pretrained(FlowConfig(pretrained=str(path), demos=FlowDemosConfig(estimator="exact")))
    assert "\n" not in str(exc.value)


def test_the_eval_oracle_flow_uses_the_pretrained_raft_that_made_the_demo_flows(tmp_path: Path) -> None:
    from types import SimpleNamespace

    from pipeline.langtomo.eval_params import EvalMetaWorldConfig, EvalMetaWorldParams
    from pipeline.langtomo.evaluate import Setup, _between

    net, path = _saved(tmp_path, raft_small, seed=0)
    f1, f2 = _frames(1, 64)
    setup = Setup(EvalMetaWorldConfig(), "models/langtomo", "no-such-folder", "raft", 64, 8, 8, {}, "videos",
                  flow_pretrained=str(path), flow_updates=3)
    flow = _between(setup)(SimpleNamespace(rgb=f1[0]), SimpleNamespace(rgb=f2[0]))
    np.testing.assert_allclose(flow, _torchvision_flow(net, f1, f2, updates=3, side=128)[0], atol=1e-4)
    p = EvalMetaWorldParams.model_validate({"flow": {"pretrained": str(path), "model": {"num_updates": 3,
                                                                                        "preset": "small"}}})
    assert (p.flow.pretrained, p.flow.model.num_updates) == (str(path), 3)  # read from section flow, rest ignored
