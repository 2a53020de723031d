"""pursuit-export: TorchScript and ONNX actors give the torchrl policy's deterministic actions."""

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

ort = pytest.importorskip("onnxruntime", reason="the export extra: pip install -e '.[export]'")
pytest.importorskip("onnxscript", reason="the export extra: pip install -e '.[export]'")

from pursuit.config import CONF_DIR as PURSUIT_CONF_DIR  # noqa: E402
from pursuit.training.export import export_actor, main  # noqa: E402

CONF_DIR = str(PURSUIT_CONF_DIR)


def save_untrained_checkpoint(directory: Path, *overrides) -> Path:
    """A checkpoint as pursuit-train writes it, of a freshly initialised policy (no training)."""
    from pursuit.config import register_configs
    from pursuit.training.builders import make_critic, make_env, make_policy, signature
    from pursuit.training.checkpoint import save_checkpoint

    register_configs()
    with initialize_config_dir(config_dir=CONF_DIR, version_base=None):
        cfg = compose("config", overrides=["env.map=tiny", "logger=none", *overrides])
    torch.manual_seed(0)
    env = make_env(cfg, 1, training=False)
    policy, critic = make_policy(cfg, env), make_critic(cfg, env)
    payload = {"iteration": 1, "frames": 32, "baseline": cfg.baseline.name, "seed": 0,
               "config": OmegaConf.to_yaml(cfg, resolve=True), "compat": signature(cfg, env),
               "policy": policy.state_dict(), "critic": critic.state_dict()}
    return save_checkpoint(payload, directory / "checkpoints", 1, periodic=False)


@pytest.fixture(scope="module")
def mlp_export(tmp_path_factory):
    run = tmp_path_factory.mktemp("mlp")
    save_untrained_checkpoint(run, "model.actor_cells=[32,32]")
    meta = export_actor(run, check_envs=2, check_steps=12)
    return Path(meta["out"]), meta


def test_onnx_matches_torchrl_on_recorded_observations(mlp_export):
    out, meta = mlp_export
    assert {p.name for p in out.iterdir()} >= {"actor.pt", "actor.pt2", "actor.onnx", "export_meta.json",
                                               "parity_observations.npz"}
    record = np.load(out / "parity_observations.npz")
    obs, actions = record["observation"], record["action"]  # torchrl's own deterministic actions
    assert obs.shape == (12, 2 * 4, 50) and actions.shape == (12, 8, 4)
    assert actions.std() > 0.01  # not a degenerate constant policy
    assert not list(out.glob("*.data")), "the ONNX file must hold its weights (one self-contained file)"
    import shutil
    import tempfile

    with tempfile.TemporaryDirectory() as elsewhere:  # the copy a user would move, alone
        moved = Path(elsewhere) / "actor.onnx"
        shutil.copy(out / "actor.onnx", moved)
        session = ort.InferenceSession(str(moved), providers=["CPUExecutionProvider"])
    onnx_actions = np.stack([session.run(["action"], {"observation": o})[0] for o in obs])
    np.testing.assert_allclose(onnx_actions, actions, atol=1e-5, rtol=0)
    # one agent alone gives the same action as inside the batch
    single = session.run(["action"], {"observation": obs[5, 3:4]})[0]
    np.testing.assert_allclose(single[0], actions[5, 3], atol=1e-5, rtol=0)
    programs = (torch.jit.load(str(out / "actor.pt")), torch.export.load(str(out / "actor.pt2")).module())
    for program in programs:
        with torch.no_grad():
            torch_actions = program(torch.from_numpy(obs[0])).numpy()
        np.testing.assert_allclose(torch_actions, actions[0], atol=1e-6, rtol=0)
    saved = json.loads((out / "export_meta.json").read_text())
    assert saved["observation"]["dim"] == 50 and saved["action_scale"] == [8.0, 4.0, 3.0, 0.8]
    assert max(saved["parity_max_abs_error"].values()) <= 1e-5


def test_gru_step_exports_with_an_explicit_hidden_state(tmp_path):
    run = tmp_path / "gru"
    save_untrained_checkpoint(run, "model=gru", "model.gru_hidden=16", "model.actor_cells=[16]")
    meta = export_actor(run, check_envs=1, check_steps=10)
    out = Path(meta["out"])
    assert meta["inputs"]["hidden"] == ["batch", 1, 16]
    record = np.load(out / "parity_observations.npz")
    session = ort.InferenceSession(str(out / "actor.onnx"), providers=["CPUExecutionProvider"])
    # Feed ONNX its own next_hidden back, from zeros at each episode start (a zero recorded state).
    hidden = None
    for obs, recorded_hidden, expected in zip(record["observation"], record["hidden"], record["action"]):
        if hidden is None or not recorded_hidden.any():
            hidden = np.zeros_like(recorded_hidden)
        action, hidden = session.run(["action", "next_hidden"], {"observation": obs, "hidden": hidden})
        np.testing.assert_allclose(action, expected, atol=1e-5, rtol=0)
    assert np.abs(hidden).max() > 0.01  # the recurrence actually carried state


@pytest.mark.parametrize("form", ["action", "pre_tanh", "action model.action_likelihood=clipped"])
@pytest.mark.parametrize("model", [[], ["model=gru", "model.gru_hidden=16", "model.actor_cells=[16]"]])
def test_residual_actor_exports_with_its_guidance_prior(tmp_path, model, form):
    run = tmp_path / "residual"
    form, *more = form.split()
    save_untrained_checkpoint(run, "model.guidance_prior=true", f"model.prior_form={form}", *more,
                              "model.actor_cells=[16]", *model)
    meta = export_actor(run, check_envs=1, check_steps=10)
    assert max(meta["parity_max_abs_error"].values()) <= 1e-5
    record = np.load(Path(meta["out"]) / "parity_observations.npz")
    # The prior drives the untrained actor: actions follow the guidance channel (50-D slice 41:44).
    forward = record["action"][..., 0]
    guidance_x = record["observation"][..., 41]
    assert np.corrcoef(forward.ravel(), guidance_x.ravel())[0, 1] > 0.5


@pytest.mark.parametrize("args, message", [
    ([], "give checkpoint=PATH"),
    (["checkpoint=/does/not/exist.pt"], "is not a checkpoint file"),
    (["checkpoint=x", "opset=eighteen"], "bad argument opset"),
])  # fmt: skip
def test_bad_input_is_one_line_and_exit_2(capsys, args, message):
    assert main(args) == 2
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(err) == 1 and message in err[0] and err[0].startswith("pursuit-export: ")


@pytest.mark.parametrize("args, message", [
    (["checkpoint=x", "atol=nan"], "atol=nan must be in (0, 0.01]"),
    (["checkpoint=x", "atol=0"], "atol=0.0 must be in"),
    (["checkpoint=x", "opset=5"], "opset=5 is out of range"),
    (["checkpoint=x", "opset=99"], "opset=99 is out of range"),
])  # fmt: skip
def test_a_tolerance_or_opset_that_would_not_hold_is_refused(capsys, args, message):
    """atol=nan used to switch the parity check off and exit 0; opset=5 printed an onnx traceback,
    wrote opset 18 and recorded 5."""
    assert main(args) == 2
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(err) == 1 and message in err[0], err


def test_the_opset_asked_for_is_the_opset_written(tmp_path):
    import onnx

    run = tmp_path / "run"
    save_untrained_checkpoint(run, "model.actor_cells=[16]")
    meta = export_actor(run, opset=20, check_envs=1, check_steps=2)
    model = onnx.load(str(Path(meta["out"]) / "actor.onnx"))
    assert {o.version for o in model.opset_import if o.domain in ("", "ai.onnx")} == {20}
    assert meta["opset"] == 20


def test_a_missing_onnx_module_writes_nothing(tmp_path, capsys, monkeypatch):
    """A missing onnxscript used to leave actor.pt and actor.pt2 without export_meta.json."""
    import pursuit.extras

    run = tmp_path / "run"
    save_untrained_checkpoint(run, "model.actor_cells=[16]")
    real = pursuit.extras.importlib.import_module

    def no_onnxscript(name, *a):
        if name == "onnxscript":
            raise ImportError(name)
        return real(name, *a)

    monkeypatch.setattr(pursuit.extras.importlib, "import_module", no_onnxscript)
    assert main([f"checkpoint={run}", f"out={tmp_path / 'out'}"]) == 2
    assert "pip install 'pursuit[export]'" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()
