"""train.update_dtype: the PPO update in bf16 autocast gives the float32 update's losses and
gradients within a stated tolerance on a fixed batch; a device without bf16 instructions falls
back to float32 with one line; ``auto`` resolves to bf16 exactly where `native_bf16` says the
device has it, the run records the dtype it used, and a resume keeps it."""

from __future__ import annotations

import warnings

import pytest
import torch
from test_train import make_cfg, run_main

import pursuit.devices as devices
import pursuit.training.train as train_module
from pursuit.devices import native_bf16, resolve_update_dtype
from pursuit.training.builders import config_from_yaml, one_collected_batch
from pursuit.training.checkpoint import load_checkpoint
from pursuit.training.train import LOSS_KEYS, make_update, train

CPU = torch.device("cpu")
NO_BF16 = "this CPU has neither AVX512-BF16 nor AMX-BF16"


def losses_and_grads(cfg, batch, loss, bf16: bool):
    loss.zero_grad()
    torch.manual_seed(0)  # the TanhNormal's entropy is estimated from a sample: the same draw
    with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
        values = loss(batch.clone())
    sum(values[k] for k in LOSS_KEYS).backward()
    grads = torch.cat([p.grad.flatten() for p in loss.parameters() if p.grad is not None])
    return {k: float(values[k].detach()) for k in (*LOSS_KEYS, "kl_approx")}, grads


@pytest.mark.parametrize("experiment", [[], ["algorithm=mappo", "algorithm.critic=centralised"],
                                        ["model.guidance_prior=true", "model.explore_std=0.05",
                                         "model.min_std=0"]])
def test_bf16_losses_and_gradients_match_float32_on_a_fixed_batch(experiment):
    """Tolerance: each loss within 2 % of its float32 value (plus 2e-3 absolute), and the whole
    gradient's direction within cosine 0.999 of float32's, its norm within 1 % (measured
    2026-12-22: cosine 0.99999, norm 0.1 %): bf16 keeps 8 mantissa bits, so the products carry
    ~0.4 % relative error and the losses' float32 reductions keep it there. The ratio's rounding
    at the collecting weights: kl_approx under 2e-3 where float32 reads ~1e-8 (measured
    2026-12-24: 5e-4 IPPO, 9e-4 MAPPO, 0 for the residual actor, whose mean is the float32
    command). MAPPO's case is the centralised critic on the state. Bf16 is emulated on a CPU
    without the instructions, so this runs anywhere."""
    cfg = make_cfg("train.num_envs=16", "train.rollout_steps=32", *experiment)
    _, _, loss, batch = one_collected_batch(cfg)
    batch = batch.reshape(-1)
    ref, ref_grad = losses_and_grads(cfg, batch, loss, bf16=False)
    fast, fast_grad = losses_and_grads(cfg, batch, loss, bf16=True)
    assert ref_grad.norm() > 0
    assert not torch.equal(ref_grad, fast_grad)  # the autocast did act
    for key in LOSS_KEYS:
        assert fast[key] == pytest.approx(ref[key], rel=0.02, abs=2e-3), key
    assert abs(ref["kl_approx"]) < 1e-6 and abs(fast["kl_approx"]) < 2e-3
    cosine = torch.nn.functional.cosine_similarity(ref_grad, fast_grad, dim=0)
    assert cosine > 0.999
    assert float(fast_grad.norm() / ref_grad.norm()) == pytest.approx(1.0, abs=0.01)


def spy_on_updates(monkeypatch) -> list:
    """The ``bf16`` argument of each `make_update` the run builds (the PPO step, the burn-in's)."""
    seen = []
    real = train_module.make_update
    monkeypatch.setattr(train_module, "make_update", lambda *a, **k: seen.append(a[3]) or real(*a, **k))
    return seen


def recorded_dtype(run_dir) -> str:
    return config_from_yaml(load_checkpoint(run_dir / "checkpoints" / "last.pt")["config"]).train.update_dtype


def test_without_bf16_instructions_the_update_falls_back_to_float32_in_one_line(monkeypatch, capsys,
                                                                               tmp_path):
    monkeypatch.setattr(devices, "native_bf16", lambda device: (False, NO_BF16))
    seen = spy_on_updates(monkeypatch)
    assert run_main(monkeypatch, "+experiment=tiny", "train.update_dtype=bfloat16", "train.total_frames=128",
                    f"hydra.run.dir={tmp_path}") == 0
    err = capsys.readouterr().err
    assert f"train.update_dtype=bfloat16: {NO_BF16}; the update runs in float32" in err
    assert seen == [False, False]  # the PPO step and the critic burn-in's step, both in float32
    assert recorded_dtype(tmp_path) == "float32"  # what ran, not what was asked for


@pytest.mark.parametrize(("native", "dtype"), [(True, "bfloat16"), (False, "float32")])
def test_auto_runs_bf16_exactly_where_the_device_has_it_and_the_run_records_which(monkeypatch, capsys,
                                                                                  tmp_path, native, dtype):
    """Through the console script: the update built, the log line, the checkpoint's config and
    the logger's config (the csv logger's hparams) all say the resolved dtype, never `auto`."""
    found = "this CPU has AVX512-BF16" if native else NO_BF16
    monkeypatch.setattr(devices, "native_bf16", lambda device: (native, found))
    seen = spy_on_updates(monkeypatch)
    assert run_main(monkeypatch, "+experiment=tiny", "train.update_dtype=auto", "train.total_frames=128",
                    f"hydra.run.dir={tmp_path}") == 0
    assert f"train.update_dtype=auto: {found}; the update runs in {dtype}" in capsys.readouterr().err
    assert seen == [native, native]
    assert recorded_dtype(tmp_path) == dtype
    hparams = next(tmp_path.glob("csv/*/texts/hparams0.txt")).read_text().splitlines()
    assert f"train.update_dtype: {dtype}" in hparams


def test_a_resume_with_auto_keeps_the_checkpoints_dtype_and_a_named_one_changes_it(monkeypatch, capsys,
                                                                                  tmp_path):
    base = ["train.total_frames=128", "train.checkpoint_every=1"]
    monkeypatch.setattr(devices, "native_bf16", lambda device: (False, NO_BF16))
    train(make_cfg(*base, "train.update_dtype=float32"), tmp_path / "first")
    first = tmp_path / "first" / "checkpoints" / "last.pt"
    # The device has bf16 now; auto keeps the float32 the checkpoint ran in.
    monkeypatch.setattr(devices, "native_bf16", lambda device: (True, "this CPU has AMX-BF16"))
    seen = spy_on_updates(monkeypatch)
    more = ["train.total_frames=256", f"train.resume={first}"]
    train(make_cfg(*more, "train.update_dtype=auto"), tmp_path / "kept")
    assert seen == [False, False] and recorded_dtype(tmp_path / "kept") == "float32"
    assert "the checkpoint's update ran in float32; this run keeps it" in capsys.readouterr().err
    train(make_cfg(*more, "train.update_dtype=bfloat16"), tmp_path / "changed")
    assert seen[2:] == [True, True] and recorded_dtype(tmp_path / "changed") == "bfloat16"
    assert "the checkpoint's update ran in float32; this run's runs in bfloat16" in capsys.readouterr().err


def test_resolve_update_dtype_in_every_case(monkeypatch):
    for native in (True, False):
        monkeypatch.setattr(devices, "native_bf16", lambda device, n=native: (n, "found"))
        bf16_or_32 = "bfloat16" if native else "float32"
        assert resolve_update_dtype("float32", CPU) == ("float32", None)
        assert resolve_update_dtype("bfloat16", CPU)[0] == bf16_or_32
        assert resolve_update_dtype("auto", CPU)[0] == bf16_or_32
        assert resolve_update_dtype("auto", CPU, stored="float32")[0] == "float32"  # kept
        assert resolve_update_dtype("auto", CPU, stored="bfloat16")[0] == bf16_or_32  # kept where it can be
        assert resolve_update_dtype("float32", CPU, stored="bfloat16")[0] == "float32"  # named: changed
        assert resolve_update_dtype("bfloat16", CPU, stored="bfloat16")[1] is None or not native
    # A checkpoint from before the key (or the key's auto) records float32 (builders.LEGACY_DEFAULTS).
    stored = config_from_yaml("seed: 0\n")
    assert stored.train.update_dtype == "float32"


def test_native_bf16_reads_the_bf16_flags_of_the_cpu(monkeypatch):
    """AVX512-BF16 or AMX-BF16; the AMX tile registers alone (amx_tile) are not bf16 products."""
    ok, found = native_bf16(CPU)
    flags = torch.cpu.get_capabilities()
    assert ok == (flags["avx512_bf16"] or flags["amx_bf16"]) and "CPU" in found
    for flags, expected in [({"avx2": True}, False), ({"amx_tile": True, "amx_int8": True}, False),
                            ({"amx_tile": True, "amx_bf16": True}, True), ({"avx512_bf16": True}, True)]:
        monkeypatch.setattr(torch.cpu, "get_capabilities", lambda flags=flags: flags)
        assert native_bf16(CPU)[0] is expected, flags


@pytest.mark.parametrize(("capability", "expected"), [((7, 0), False), ((7, 5), False), ((8, 0), True),
                                                      ((9, 0), True)])
def test_native_bf16_on_cuda_is_compute_capability_8_of_the_named_card(monkeypatch, capability, expected):
    """Not torch.cuda.is_bf16_supported(), which by default also says True where bf16 is emulated
    (a V100, 7.0; a T4, 7.5) and reads the current card, not the one named."""
    asked = []
    monkeypatch.setattr(torch.version, "hip", None)
    monkeypatch.setattr(torch.cuda, "get_device_name", lambda device=None: "a card")
    monkeypatch.setattr(torch.cuda, "get_device_capability",
                        lambda device=None: asked.append(device) or capability)
    monkeypatch.setattr(torch.cuda, "is_bf16_supported", lambda *a, **k: True)
    ok, found = native_bf16(torch.device("cuda:1"))
    assert ok is expected and f"{capability[0]}.{capability[1]}" in found
    assert asked == [torch.device("cuda:1")]


def test_the_updates_autocast_follows_the_networks_device(monkeypatch):
    """The same update code casts on the device it runs on: a CUDA autocast for CUDA weights (built
    here without a GPU, where torch disables it with a warning), the CPU's for CPU weights; and
    `make_update` takes the device from the parameters, not from a fixed name."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "CUDA is not available ... Disabling autocast"
        cuda = devices.autocast(torch.device("cuda:0"), True)
    assert (cuda.device, cuda.fast_dtype) == ("cuda", torch.bfloat16)
    cpu = devices.autocast(CPU, True)
    assert (cpu.device, cpu.fast_dtype, cpu._enabled) == ("cpu", torch.bfloat16, True)
    assert devices.autocast(CPU, False)._enabled is False

    cfg = make_cfg()
    _, _, loss, batch = one_collected_batch(cfg)
    asked = []
    monkeypatch.setattr(train_module, "autocast", lambda device, bf16: asked.append(device) or
                        devices.autocast(device, bf16))
    update = make_update(loss, torch.optim.Adam(loss.parameters()), 1.0, bf16=True)
    update(batch.reshape(-1)[:64])
    assert asked == [next(loss.parameters()).device]
