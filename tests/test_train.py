"""The shared training loop: schedules, EMA, clipping, resume, SIGTERM, torchrun (docs/design.md §7)."""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file
from torch import nn
from train_tiny import TinyMLP, make_batch, mse_loss, tiny_config

from pipeline.errors import LangvideoError
from pipeline.train import (
    clip_gradients,
    ema_update,
    fit,
    make_ema,
    make_optimizer,
    make_scheduler,
    seed_everything,
    step_generator,
)
from pipeline.train.params import TrainConfig

ROOT = Path(__file__).resolve().parents[1]
TINY = ROOT / "tests" / "train_tiny.py"
ENV = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(ROOT)}


def _lrs(cfg: TrainConfig) -> list[float]:
    """The learning rate used at every step of cfg.steps."""
    opt = make_optimizer(nn.Linear(2, 1), cfg)
    sched = make_scheduler(opt, cfg)
    out = []
    for _ in range(cfg.steps):
        out.append(opt.param_groups[0]["lr"])
        opt.step()
        sched.step()
    return out


def _tiny_fit(tmp: Path, cfg: TrainConfig, dropout: float = 0.2, batch_fn=None, **kw):
    seed_everything(0)
    return fit(TinyMLP(dropout), batch_fn or make_batch, mse_loss, cfg, seed=0, ckpt_dir=tmp, **kw)


def _weights(model: nn.Module) -> dict[str, torch.Tensor]:
    return {k: v.detach().clone() for k, v in model.state_dict().items()}


def _assert_same_weights(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> None:
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), k


# --- schedules, EMA, clipping -------------------------------------------------------------------------

def test_onecycle_starts_at_lr_over_25_peaks_at_pct_start_and_ends_at_min_lr():
    lrs = _lrs(TrainConfig(steps=100, lr=1e-3, schedule="onecycle", pct_start=0.05))
    assert lrs[0] == pytest.approx(1e-3 / 25)  # OneCycle div_factor 25
    assert max(range(100), key=lrs.__getitem__) == 4  # rises over 5 % of 100 steps: steps 0..4
    assert lrs[4] == pytest.approx(1e-3)
    assert lrs[2] == pytest.approx(1e-3 / 25 + (1e-3 - 1e-3 / 25) * 0.5)  # cosine rise, half-way at step 2
    assert lrs[99] == pytest.approx(1e-3 / 25 / 1e4)  # final_div_factor 1e4


def test_cosine_warmup_endpoints_and_midpoint():
    lrs = _lrs(TrainConfig(steps=20, lr=1e-3, schedule="cosine", warmup_steps=4))
    assert lrs[0] == 0.0
    assert lrs[2] == pytest.approx(0.5e-3)
    assert lrs[4] == pytest.approx(1e-3)
    assert lrs[12] == pytest.approx(0.5e-3)  # half-way through the 16 decay steps
    assert lrs[19] == pytest.approx(1e-3 * 0.5 * (1 + math.cos(math.pi * 15 / 16)))


def test_constant_with_warmup():
    lrs = _lrs(TrainConfig(steps=10, lr=2e-3, schedule="constant", warmup_steps=4))
    assert lrs == pytest.approx([0.0, 5e-4, 1e-3, 1.5e-3] + [2e-3] * 6)
    assert _lrs(TrainConfig(steps=3, lr=2e-3, schedule="constant", warmup_steps=0)) == [2e-3] * 3


def test_ema_update_matches_hand_computation():
    model = nn.Linear(2, 1)
    with torch.no_grad():
        model.weight.copy_(torch.tensor([[1.0, 2.0]]))
        model.bias.fill_(-1.0)
    ema = make_ema(model)
    with torch.no_grad():
        model.weight.copy_(torch.tensor([[3.0, 0.0]]))
        model.bias.fill_(1.0)
    ema_update(ema, model, decay=0.75)  # ema = 0.75·ema + 0.25·θ
    assert torch.equal(ema.weight, torch.tensor([[1.5, 1.5]]))
    assert torch.equal(ema.bias, torch.tensor([-0.5]))
    assert not ema.weight.requires_grad


def test_clipping_caps_the_global_norm():
    a, b = nn.Parameter(torch.zeros(2)), nn.Parameter(torch.zeros(1))
    a.grad, b.grad = torch.tensor([3.0, 0.0]), torch.tensor([4.0])  # global norm 5
    assert clip_gradients([a, b], 1.0) == pytest.approx(5.0)
    assert torch.cat([a.grad, b.grad]).norm().item() == pytest.approx(1.0)
    assert torch.allclose(a.grad, torch.tensor([0.6, 0.0])) and torch.allclose(b.grad, torch.tensor([0.8]))
    assert clip_gradients([a, b], 0.0) == pytest.approx(1.0)  # 0 disables: norm reported, grads untouched
    assert torch.allclose(b.grad, torch.tensor([0.8]))


# --- fit in this process ------------------------------------------------------------------------------

@pytest.mark.parametrize("bf16", [False, True])
def test_loss_decreases_on_the_tiny_regression(tmp_path, bf16):
    res = _tiny_fit(tmp_path, tiny_config(60, bf16=bf16))
    assert res.steps == 60 and len(res.losses) == 60 and res.resumed_from is None
    first, last = sum(res.losses[:10]) / 10, sum(res.losses[-10:]) / 10
    assert last < 0.3 * first, (first, last)
    assert res.ema is not None and not res.ema.net[0].weight.requires_grad
    assert not torch.equal(res.ema.net[0].weight, res.model.net[0].weight)


def test_crash_then_resume_continues_the_loss_curve_and_the_dvclive_log(tmp_path):
    cfg = tiny_config(12)  # checkpoints at 5, 10, 12; dvclive rows at even steps and 11
    ref = _tiny_fit(tmp_path / "ref", cfg)

    def crashing(step: int, g: torch.Generator):
        if step == 8:
            raise RuntimeError("crash")
        return make_batch(step, g)

    live = tmp_path / "live"
    with pytest.raises(RuntimeError, match="crash"):
        _tiny_fit(tmp_path / "run", cfg, batch_fn=crashing, live_dir=live)  # rows 0..6 logged, checkpoint 5
    res = _tiny_fit(tmp_path / "run", cfg, live_dir=live)
    assert res.resumed_from == 5
    assert res.losses == ref.losses  # exact: data, dropout RNG, optimiser and schedule all resumed
    _assert_same_weights(_weights(res.model), _weights(ref.model))
    _assert_same_weights(_weights(res.ema), _weights(ref.ema))
    rows = (live / "plots" / "metrics" / "train" / "loss.tsv").read_text().split("\n")[1:-1]
    assert [int(r.split("\t")[0]) for r in rows] == [0, 2, 4, 6, 8, 10, 11]  # step 6 once, not twice
    assert [float(r.split("\t")[1]) for r in rows] == [ref.losses[s] for s in (0, 2, 4, 6, 8, 10, 11)]
    # determinism: same params, byte-identical checkpoint files
    for name in ("state.pt", "model-00000012.safetensors", "ema-00000012.safetensors"):
        assert (tmp_path / "run" / name).read_bytes() == (tmp_path / "ref" / name).read_bytes(), name
    assert sorted(p.name for p in (tmp_path / "run").iterdir()) == [
        "ema-00000012.safetensors", "model-00000012.safetensors", "state.pt"]  # older weights removed


def test_rerun_on_a_complete_checkpoint_rewrites_the_deleted_dvclive_log(tmp_path):
    """DVC deletes a stage's outputs (the dvclive folder) before rerunning it, e.g. after an edit of the
    evaluation code: the finished checkpoint must still give the whole training log back."""
    cfg = tiny_config(12)
    live = tmp_path / "live"
    first = _tiny_fit(tmp_path / "run", cfg, live_dir=live)
    tsv = live / "plots" / "metrics" / "train" / "loss.tsv"
    expected = tsv.read_text()
    shutil.rmtree(live)
    again = _tiny_fit(tmp_path / "run", cfg, live_dir=live)
    assert again.resumed_from == 12 and again.losses == first.losses
    assert tsv.read_text() == expected
    assert (live / "plots" / "metrics" / "train" / "lr.tsv").is_file()


def test_checkpoint_of_the_same_run_resumes_and_of_another_run_is_ignored(tmp_path, capsys):
    cfg = tiny_config(6)
    first = _tiny_fit(tmp_path, cfg)
    again = _tiny_fit(tmp_path, cfg)  # complete checkpoint: nothing left to train
    assert again.resumed_from == 6 and again.losses == first.losses
    _assert_same_weights(_weights(again.model), _weights(first.model))
    capsys.readouterr()

    other = _tiny_fit(tmp_path, tiny_config(6, lr=5e-3))
    assert other.resumed_from is None and other.losses != first.losses
    assert "ignoring a checkpoint of another run" in capsys.readouterr().out
    assert _tiny_fit(tmp_path, tiny_config(6, lr=5e-3)).resumed_from == 6  # it was overwritten
    assert _tiny_fit(tmp_path, cfg, fingerprint={"gamma": 0.5}).resumed_from is None  # stage extras count
    # log and checkpoint cadence do not change the curve, so they do not block a resume
    assert _tiny_fit(tmp_path, tiny_config(6, log_every=3, checkpoint_every=2),
                     fingerprint={"gamma": 0.5}).resumed_from == 6


def test_workers_prefetch_the_same_batches(tmp_path):
    a = _tiny_fit(tmp_path / "a", tiny_config(8))
    b = _tiny_fit(tmp_path / "b", tiny_config(8, num_workers=1))
    assert a.losses == b.losses


def test_tied_weights_checkpoint_and_resume(tmp_path):
    class Tied(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.emb = nn.Embedding(5, 4)
            self.head = nn.Linear(4, 5, bias=False)
            self.head.weight = self.emb.weight

        def forward(self, ids: torch.Tensor) -> torch.Tensor:
            return self.head(self.emb(ids))

    def batch_fn(step: int, g: torch.Generator) -> torch.Tensor:
        return torch.randint(0, 5, (6,), generator=g)

    def loss_fn(model: nn.Module, ids: torch.Tensor) -> dict[str, torch.Tensor]:
        return {"loss": nn.functional.cross_entropy(model(ids), ids)}

    cfg = tiny_config(4, ema_decay=0.0)
    first = fit(Tied(), batch_fn, loss_fn, cfg, seed=1, ckpt_dir=tmp_path)
    again = fit(Tied(), batch_fn, loss_fn, cfg, seed=1, ckpt_dir=tmp_path)
    assert again.resumed_from == 4 and again.ema is None
    assert again.model.head.weight is again.model.emb.weight
    assert torch.equal(again.model.emb.weight, first.model.emb.weight)


def test_bad_loss_fn_output_and_divergence_are_clear_errors(tmp_path):
    model = TinyMLP()
    with pytest.raises(LangvideoError, match="'loss' entry"):
        fit(model, make_batch, lambda m, b: {"mse": mse_loss(m, b)["loss"]}, tiny_config(2), seed=0,
            ckpt_dir=tmp_path / "a")
    with pytest.raises(LangvideoError, match="not finite at step 0"):
        fit(model, make_batch, lambda m, b: {"loss": mse_loss(m, b)["loss"] * float("nan")}, tiny_config(2),
            seed=0, ckpt_dir=tmp_path / "b")


# --- subprocesses: SIGTERM and torchrun ---------------------------------------------------------------

def _tiny(tmp: Path, *args: str) -> list[str]:
    return [sys.executable, str(TINY), "--ckpt", str(tmp / "ckpt"), "--out", str(tmp / "out"), *args]


def _run(cmd: list[str], timeout: float) -> subprocess.CompletedProcess:
    """Run in its own session, so a timeout kills torchrun's workers too, not just the launcher."""
    with subprocess.Popen(cmd, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                          start_new_session=True) as proc:
        try:
            out, err = proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            raise
    return subprocess.CompletedProcess(cmd, proc.returncode, out, err)


def _result(tmp: Path) -> dict:
    return json.loads((tmp / "out" / "result.json").read_text())


def test_sigterm_saves_exits_143_and_the_relaunch_matches_an_uninterrupted_run(tmp_path):
    ref, run = tmp_path / "ref", tmp_path / "run"
    assert _run(_tiny(ref, "--dropout", "0.2"), timeout=120).returncode == 0

    state = run / "ckpt" / "state.pt"
    with subprocess.Popen(_tiny(run, "--dropout", "0.2", "--sleep", "0.1"), env=ENV, stdout=subprocess.PIPE,
                          stderr=subprocess.PIPE, text=True) as proc:
        try:
            deadline = time.monotonic() + 90
            while not state.exists() and proc.poll() is None and time.monotonic() < deadline:
                time.sleep(0.05)  # the first checkpoint (step 5) is the marker that training is under way
            assert state.exists(), "no checkpoint appeared"
            proc.send_signal(signal.SIGTERM)
            out, err = proc.communicate(timeout=60)
        finally:
            if proc.poll() is None:
                proc.kill()
    assert proc.returncode == 143, err
    assert "SIGTERM, stopped after step" in out
    step = torch.load(state, weights_only=True)["step"]
    assert 5 <= step < 40
    assert not (run / "out" / "result.json").exists()

    assert _run(_tiny(run, "--dropout", "0.2"), timeout=120).returncode == 0
    resumed, full = _result(run), _result(ref)
    assert resumed["resumed_from"] == step
    assert resumed["losses"] == full["losses"]  # step for step, exactly
    _assert_same_weights(load_file(run / "out" / "rank0.safetensors"),
                         load_file(ref / "out" / "rank0.safetensors"))


def test_torchrun_two_ranks_end_identical_and_average_their_own_batches(tmp_path):
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node=2",
           *_tiny(tmp_path, "--steps", "20")[1:]]
    proc = _run(cmd, timeout=120)
    assert proc.returncode == 0, proc.stderr[-3000:]
    w0, w1 = (load_file(tmp_path / "out" / f"rank{r}.safetensors") for r in (0, 1))
    _assert_same_weights(w0, w1)
    state = torch.load(tmp_path / "ckpt" / "state.pt", weights_only=True)
    assert state["step"] == 20 and len(state["rng"]) == 2 and state["rng"][0] != state["rng"][1]
    _assert_same_weights(load_file(tmp_path / "ckpt" / "model-00000020.safetensors"), w0)

    # one process on both ranks' batches (equal sizes: the mean of the two means) gives the same weights
    def both_ranks(step: int, g: torch.Generator):
        parts = [make_batch(step, step_generator(0, step, r)) for r in (0, 1)]
        return torch.cat([p[0] for p in parts]), torch.cat([p[1] for p in parts])

    ref = _tiny_fit(tmp_path / "ref", tiny_config(20), dropout=0.0, batch_fn=both_ranks)
    assert _result(tmp_path)["losses"][0] != ref.losses[0]  # rank 0's loss is over its own half
    for k, v in _weights(ref.model).items():
        assert torch.allclose(w0[k], v, atol=1e-5), k


# --- resume means the same code -------------------------------------------------------------------

def test_code_digest_covers_every_source_file_but_not_bytecode(tmp_path):
    from pipeline.train.checkpoint import code_digest

    pkg = tmp_path / "pipeline"
    shutil.copytree(ROOT / "pipeline", pkg, ignore=shutil.ignore_patterns("__pycache__"))
    before = code_digest(pkg)
    (pkg / "__pycache__").mkdir()
    (pkg / "__pycache__" / "config.cpython-311.pyc").write_bytes(b"bytecode")
    assert code_digest(pkg) == before
    loss = pkg / "flow" / "loss.py"
    loss.write_text(loss.read_text().replace(".abs().sum(dim=2)", ".pow(2).sum(dim=2)"))
    assert code_digest(pkg) != before


def test_a_finished_checkpoint_is_not_resumed_after_a_code_edit(tmp_path):
    """DVC reruns a stage whose code changed; fit must then train afresh, not load the old finished weights."""
    copy = tmp_path / "repo"
    shutil.copytree(ROOT / "pipeline", copy / "pipeline", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(TINY, copy / "train_tiny.py")
    env = {**ENV, "PYTHONPATH": str(copy)}
    run = [sys.executable, str(copy / "train_tiny.py"), "--ckpt", str(tmp_path / "ckpt"), "--steps", "6"]

    def result(out: str) -> dict:
        subprocess.run([*run, "--out", str(tmp_path / out)], env=env, check=True, capture_output=True)
        return json.loads((tmp_path / out / "result.json").read_text())

    first = result("a")
    assert first["resumed_from"] is None
    assert result("b")["resumed_from"] == 6  # same code: the finished run is reused
    optim = copy / "pipeline" / "train" / "optim.py"  # an edit to the loop's code (here: AdamW's betas)
    optim.write_text(optim.read_text().replace("betas=cfg.betas", "betas=(0.5, 0.9)"))
    edited = result("c")
    assert edited["resumed_from"] is None and edited["losses"][1:] != first["losses"][1:]
