"""The `device` and `deterministic` params: device choice, backend, autocast, determinism and the smoke bench."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import torch
from torch import nn

from pipeline.errors import ConfigError
from pipeline.flow.configuration_flow import RAFTConfig
from pipeline.flow.estimators import make_estimator
from pipeline.flow.modeling_flow import RAFTFlow
from pipeline.train.device import (
    autocast,
    dist_backend,
    native_bf16,
    precision_info,
    resolve_bf16,
    resolve_device,
    set_deterministic,
)

ROOT = Path(__file__).resolve().parents[1]


def test_auto_is_the_cpu_without_cuda_and_cuda_is_refused_there() -> None:
    if torch.cuda.is_available():  # a GPU machine: auto takes the GPU of this rank
        assert resolve_device("auto") == torch.device("cuda", 0)
        return
    assert resolve_device("auto") == torch.device("cpu") == resolve_device("cpu")
    for name in ("cuda", "cuda:0"):
        with pytest.raises(ConfigError, match=f"device '{name}': this machine has no CUDA device"):
            resolve_device(name)
    with pytest.raises(ConfigError, match="not auto, cpu, cuda or cuda:N"):
        resolve_device("tpu")


def test_on_a_gpu_machine_each_torchrun_rank_takes_its_own_gpu(monkeypatch: pytest.MonkeyPatch) -> None:
    # no GPU here: the two CUDA queries are stood in for, the choice logic itself is what runs
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 2)
    monkeypatch.setenv("LOCAL_RANK", "1")
    assert resolve_device("auto") == torch.device("cuda", 1) == resolve_device("cuda")
    assert resolve_device("cuda:0") == torch.device("cuda", 0)
    with pytest.raises(ConfigError, match="cuda:2 does not exist"):
        resolve_device("cuda:2")
    assert dist_backend(torch.device("cuda", 1)) == "nccl" and dist_backend(torch.device("cpu")) == "gloo"


def test_autocast_follows_the_device_and_the_bf16_switch() -> None:
    x = torch.randn(4, 4)
    with autocast(torch.device("cpu"), True):
        assert (x @ x).dtype == torch.bfloat16
    with autocast(torch.device("cpu"), False):
        assert (x @ x).dtype == torch.float32


def _cpu_kind(monkeypatch: pytest.MonkeyPatch, amx: bool, avx512_bf16: bool, capability: str,
              onednn_bf16: bool = True) -> None:
    """Stand in for torch's CPU queries: the rule of native_bf16 itself is what runs."""
    monkeypatch.setattr(torch.cpu, "_is_amx_tile_supported", lambda: amx)
    monkeypatch.setattr(torch.cpu, "_is_avx512_bf16_supported", lambda: avx512_bf16)
    monkeypatch.setattr(torch.backends.cpu, "get_cpu_capability", lambda: capability)
    monkeypatch.setattr(torch.ops.mkldnn, "_is_mkldnn_bf16_supported", lambda: onednn_bf16)


@pytest.mark.parametrize(("kind", "amx", "avx512_bf16", "capability", "onednn", "native"), [
    ("AMX", True, True, "AVX512", True, True),
    ("AVX-512-BF16 without AMX", False, True, "AVX512", True, True),
    ("AVX-512 without bf16", False, False, "AVX512", False, False),
    ("AVX2 only", False, False, "AVX2", False, False),
    ("AMX limited to AVX2 (ATEN_CPU_CAPABILITY=avx2)", True, True, "AVX2", True, False),
    ("AMX with oneDNN limited (ONEDNN_MAX_CPU_ISA=AVX2)", True, True, "AVX512", False, False),
])
def test_bf16_auto_is_on_only_where_the_cpu_runs_bf16_natively(monkeypatch: pytest.MonkeyPatch, kind: str,
                                                                amx: bool, avx512_bf16: bool, capability: str,
                                                                onednn: bool, native: bool) -> None:
    _cpu_kind(monkeypatch, amx, avx512_bf16, capability, onednn)
    cpu = torch.device("cpu")
    assert native_bf16(cpu) is native, kind
    assert resolve_bf16("auto", cpu) is native, kind
    assert resolve_bf16(True, cpu) is True and resolve_bf16(False, cpu) is False, kind  # forcing wins over auto
    info = precision_info(cpu, eval="auto", demos=True)
    assert info["native_bf16"] is native and info["cpu_capability"] == capability
    assert info["bf16"] == {"eval": {"set": "auto", "ran": native}, "demos": {"set": True, "ran": True}}


@pytest.mark.parametrize(("capability", "supported"), [((9, 0), True), ((8, 0), True), ((7, 5), False),
                                                       ((6, 1), False)])
def test_bf16_auto_on_cuda_follows_the_gpu_s_compute_capability(monkeypatch: pytest.MonkeyPatch,
                                                                capability: tuple[int, int], supported: bool) -> None:
    _cpu_kind(monkeypatch, False, False, "AVX2")  # the host CPU does not matter for a CUDA device
    # torch's is_bf16_supported() says yes on a Turing or Pascal card too (emulated bf16): it must not decide
    monkeypatch.setattr(torch.cuda, "is_bf16_supported", lambda *a, **k: True)
    asked = []
    monkeypatch.setattr(torch.cuda, "get_device_capability", lambda d=None: asked.append(d) or capability)
    gpu = torch.device("cuda", 1)
    assert native_bf16(gpu) is supported and resolve_bf16("auto", gpu) is supported
    assert asked and all(d == gpu for d in asked)  # the device in use, not the current one
    assert resolve_bf16(False, gpu) is False and resolve_bf16(True, gpu) is True


def test_bf16_auto_reaches_the_training_loop_and_the_params(monkeypatch: pytest.MonkeyPatch,
                                                            tmp_path: Path) -> None:
    from train_tiny import TinyMLP, make_batch, mse_loss, tiny_config

    from pipeline.flow.params import FlowConfig
    from pipeline.langtomo.eval_params import EvalMetaWorldConfig
    from pipeline.train import fit

    assert FlowConfig().eval_bf16 == "auto" and FlowConfig().demos.bf16 == "auto"
    assert EvalMetaWorldConfig().bf16 == "auto" and EvalMetaWorldConfig(bf16=False).bf16 is False
    seen = []
    monkeypatch.setattr("pipeline.train.loop.autocast", lambda device, bf16: seen.append(bf16) or autocast(device,
                                                                                                         False))
    for native in (True, False):
        _cpu_kind(monkeypatch, native, native, "AVX512" if native else "AVX2", native)
        seen.clear()
        fit(TinyMLP(), make_batch, mse_loss, tiny_config(2, bf16="auto"), seed=0,
            ckpt_dir=tmp_path / str(native), device="cpu")
        assert seen == [native, native]


def test_deterministic_switch() -> None:
    try:
        set_deterministic(True)
        assert torch.are_deterministic_algorithms_enabled() and not torch.backends.cudnn.benchmark
        set_deterministic(False)
        assert not torch.are_deterministic_algorithms_enabled()
    finally:
        set_deterministic(False)


def test_device_param_reaches_fit_and_predict(tmp_path: Path) -> None:
    from train_tiny import TinyMLP, make_batch, mse_loss, tiny_config

    from pipeline.train import fit

    result = fit(TinyMLP(), make_batch, mse_loss, tiny_config(2), seed=0, ckpt_dir=tmp_path, device="cpu")
    assert next(result.model.parameters()).device.type == "cpu"
    model = RAFTFlow(RAFTConfig(num_updates=1))
    estimate = make_estimator("raft", model, device="cpu")
    frames = torch.zeros(1, 64, 64, 3, dtype=torch.uint8).numpy()
    assert estimate(frames, frames).shape == (1, 64, 64, 2)
    if not torch.cuda.is_available():
        with pytest.raises(ConfigError, match="no CUDA device"):
            fit(nn.Linear(8, 1), make_batch, mse_loss, tiny_config(1), seed=0, ckpt_dir=tmp_path / "c",
                device="cuda")


def test_device_smoke_bench_runs_every_model_and_prints_its_table() -> None:
    proc = subprocess.run([sys.executable, "bench/device_smoke.py", "--device", "cpu", "--steps", "2", "--pairs",
                           "2", "--skip-paper"], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    rows = [line for line in proc.stdout.splitlines() if line.startswith("| flow raft")]
    assert len(rows) == 1 and "| cpu |" in rows[0]
