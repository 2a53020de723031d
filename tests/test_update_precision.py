"""train.update_dtype: the PPO update in bf16 autocast gives the float32 update's losses and
gradients within a stated tolerance on a fixed batch, and a device without bf16 instructions
falls back to float32 with one line."""

from __future__ import annotations

import pytest
import torch
from test_train import make_cfg, run_main

import pursuit.training.train as train_module
from pursuit.devices import native_bf16
from pursuit.training.builders import one_collected_batch
from pursuit.training.train import LOSS_KEYS


def losses_and_grads(cfg, batch, loss, bf16: bool):
    loss.zero_grad()
    with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
        values = loss(batch.clone())
    sum(values[k] for k in LOSS_KEYS).backward()
    grads = torch.cat([p.grad.flatten() for p in loss.parameters() if p.grad is not None])
    return {k: float(values[k].detach()) for k in LOSS_KEYS}, grads


@pytest.mark.parametrize("experiment", [[], ["model.guidance_prior=true", "model.explore_std=0.05",
                                              "model.min_std=0"]])
def test_bf16_losses_and_gradients_match_float32_on_a_fixed_batch(experiment):
    """Tolerance: each loss within 2 % of its float32 value (plus 2e-3 absolute), and the whole
    gradient's direction within cosine 0.999 of float32's, its norm within 1 % (measured
    2026-12-22: cosine 0.99999, norm 0.1 %): bf16 keeps 8
    mantissa bits, so the products carry ~0.4 % relative error and the losses' float32 reductions
    keep it there. Bf16 is emulated on a CPU without the instructions, so this runs anywhere."""
    cfg = make_cfg("train.num_envs=16", "train.rollout_steps=32", *experiment)
    _, _, loss, batch = one_collected_batch(cfg)
    batch = batch.reshape(-1)
    ref, ref_grad = losses_and_grads(cfg, batch, loss, bf16=False)
    fast, fast_grad = losses_and_grads(cfg, batch, loss, bf16=True)
    assert ref_grad.norm() > 0
    assert not torch.equal(ref_grad, fast_grad)  # the autocast did act
    for key in ref:
        assert fast[key] == pytest.approx(ref[key], rel=0.02, abs=2e-3), key
    cosine = torch.nn.functional.cosine_similarity(ref_grad, fast_grad, dim=0)
    assert cosine > 0.999
    assert float(fast_grad.norm() / ref_grad.norm()) == pytest.approx(1.0, abs=0.01)


def test_without_bf16_instructions_the_update_falls_back_to_float32_in_one_line(monkeypatch, capsys,
                                                                               tmp_path):
    found = "this CPU has neither AVX512-BF16 nor AMX"
    monkeypatch.setattr(train_module, "native_bf16", lambda device: (False, found))
    seen = []
    real = train_module.make_update
    monkeypatch.setattr(train_module, "make_update", lambda *a, **k: seen.append(a[3]) or real(*a, **k))
    assert run_main(monkeypatch, "+experiment=tiny", "train.update_dtype=bfloat16", "train.total_frames=128",
                    f"hydra.run.dir={tmp_path}") == 0
    err = capsys.readouterr().err
    assert f"train.update_dtype=bfloat16: {found}; the update runs in float32" in err
    assert seen == [False, False]  # the PPO step and the critic burn-in's step, both in float32


def test_native_bf16_reports_what_this_cpu_has():
    ok, found = native_bf16(torch.device("cpu"))
    assert ok == (torch.cpu._is_avx512_bf16_supported() or torch.cpu._is_amx_tile_supported())
    assert "CPU" in found
