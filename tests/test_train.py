"""`pursuit-train` end to end on the tiny map: every baseline through the real CLI, resume, bad input."""

import math
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir

from pursuit.training.checkpoint import CheckpointError, load_checkpoint
from pursuit.training.train import CONF_DIR, main, train

BASELINES = {"ours_lite": 50, "full_obs": 83, "euclidean": 50, "local_no_gate": 50, "ctde_mappo": 50}
CLI = Path(sys.executable).parent / "pursuit-train"
TINY = ["+experiment=tiny"]


def cli_env():
    return {**os.environ, "OMP_NUM_THREADS": "1", "WANDB_MODE": "offline", "WANDB_SILENT": "true"}


def make_cfg(*overrides):
    with initialize_config_dir(config_dir=CONF_DIR, version_base=None):
        return compose("config", overrides=[*TINY, *overrides])


def run_main(monkeypatch, *args) -> int:
    """The console script's `main` in this process (saves the interpreter start-up); returns its exit code."""
    monkeypatch.setattr(sys, "argv", ["pursuit-train", *args])
    monkeypatch.setenv("HYDRA_FULL_ERROR", "1")
    try:
        main()
    except SystemExit as exc:
        return int(exc.code)
    return 0


def scalars(job: Path, name: str) -> list[float]:
    path = next(job.glob(f"csv/*/scalars/{name}.csv"))
    return [float(line.split(",")[1]) for line in path.read_text().splitlines()]


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    """One Hydra multirun over every baseline: one interpreter start-up for all of them."""
    sweep_dir = tmp_path_factory.mktemp("sweep")
    proc = subprocess.run(
        [str(CLI), "-m", *TINY, f"baseline={','.join(BASELINES)}", f"hydra.sweep.dir={sweep_dir}"],
        env=cli_env(), capture_output=True, text=True, timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return sweep_dir


@pytest.mark.parametrize("baseline", sorted(BASELINES))
def test_every_baseline_trains_through_the_cli(sweep, baseline):
    job = sweep / f"{baseline}_s0"  # one output dir per job, named by baseline and seed
    payload = load_checkpoint(job / "checkpoints" / "last.pt")
    assert payload["baseline"] == baseline and payload["iteration"] == 2
    assert payload["compat"]["obs_dim"] == BASELINES[baseline]
    assert payload["compat"]["critic"] == ("centralised" if baseline == "ctde_mappo" else "decentralised")
    for name in ("train/loss_objective", "train/loss_critic", "train/grad_norm", "train/entropy"):
        values = scalars(job, name)
        assert len(values) == 2 and all(math.isfinite(v) for v in values), name
    assert scalars(job, "curriculum/stage")[0] == 1
    hparams = next(job.glob("csv/*/texts/hparams*")).read_text()
    assert f"baseline.name: {baseline}" in hparams and "logger.job_type: train" in hparams


def test_unknown_baseline_is_one_line(tmp_path):
    proc = subprocess.run([str(CLI), "baseline=nope", f"hydra.run.dir={tmp_path}"], env=cli_env(),
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "baseline/nope" in lines[0] and "ours_lite" in lines[0], proc.stderr


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (["train.lr=-0.001"], "train.lr=-0.001 must be > 0"),
        (["train.lrr=0.1"], "train.lrr"),
        (["train.resume=/no/such/checkpoint.pt"], "does not exist"),
        (["+train.lrr=0.1"], "train.lrr is not a config key (did you mean train.lr?)"),
        (["+foo=1"], "foo is not a config key"),
    ],
)
def test_bad_input_is_one_line(monkeypatch, capsys, tmp_path, args, expected):
    assert run_main(monkeypatch, *TINY, *args, f"hydra.run.dir={tmp_path}") == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and expected in err[0], err


@pytest.mark.parametrize("damage", ["all_occupied", "one_voxel", "tensorboard_missing", "corrupt_resume"])
def test_bad_maps_extras_and_checkpoints_are_one_line(monkeypatch, capsys, tmp_path, damage):
    from pursuit.world.voxel_map import VoxelMap

    args, expected = [], ""
    if damage == "all_occupied":
        VoxelMap(torch.ones(6, 6, 4, dtype=torch.bool)).save(tmp_path / "full.npz")
        args, expected = [f"env.map={tmp_path / 'full.npz'}"], "has no free voxel"
    elif damage == "one_voxel":
        VoxelMap(torch.zeros(1, 1, 1, dtype=torch.bool)).save(tmp_path / "one.npz")
        args, expected = [f"env.map={tmp_path / 'one.npz'}"], "26 neighbours are free"
    elif damage == "tensorboard_missing":
        try:
            import tensorboard  # noqa: F401
        except ImportError:
            args, expected = ["logger=tensorboard"], "pursuit[tensorboard]"
        else:
            pytest.skip("tensorboard is installed here")
    else:
        train(make_cfg(), tmp_path / "first")
        last = tmp_path / "first" / "checkpoints" / "last.pt"
        raw = bytearray(last.read_bytes())
        for i in range(len(raw) // 2, len(raw) // 2 + 256):
            raw[i] ^= 0xFF
        last.write_bytes(bytes(raw))
        args, expected = [f"train.resume={last}"], str(last)
    assert run_main(monkeypatch, *TINY, *args, f"hydra.run.dir={tmp_path / 'run'}") == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and expected in err[0], err


def test_mismatched_checkpoint_is_one_line(monkeypatch, capsys, sweep, tmp_path):
    full_obs = sweep / "full_obs_s0" / "checkpoints" / "last.pt"  # 83-D weights
    code = run_main(monkeypatch, *TINY, "baseline=ours_lite", f"train.resume={full_obs}",
                    f"hydra.run.dir={tmp_path}")
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1
    assert "obs_dim is 83 there but 50 here" in err[0] and "baseline=full_obs" in err[0]


# A GRU's hidden state lives in the collector's carrier, a gated stage's step counters in the
# VisibilityGate: the second case needs both restored.
@pytest.mark.parametrize("extra", [(), ("model=gru", "model.gru_hidden=16", "train.minibatch_size=32",
                                        "train.curriculum.start_stage=3", "train.curriculum.final_stage=5"),
                                   ("model.guidance_prior=true", "train.lr_schedule=adaptive",
                                    "algorithm.target_kl=0.05"),
                                   ("model.guidance_prior=true", "model.prior=intercept",
                                    "train.chase_starts.fraction=0.5", "train.chase_starts.pool_size=8",
                                    "train.chase_starts.max_steps=40", "env.reward.lambda_shape=0.1",
                                    "train.evader_geodesic_fraction=0.5")],
                         ids=["mlp", "gru-gated", "residual-adaptive", "learning-signal"])
def test_resumed_run_equals_unbroken_run(tmp_path, extra):
    """Killed after a checkpoint and resumed from it, a run ends bit for bit where the unbroken one
    does, although neither resets its episodes at the checkpoint (the running ones continue)."""
    base = ["train.total_frames=512", "train.checkpoint_every=2", "train.lr_schedule=linear", *extra]
    train(make_cfg(*base), tmp_path / "unbroken")
    killed_after_2 = tmp_path / "unbroken" / "checkpoints" / "iter_0000002.pt"
    resumed_cfg = make_cfg(*base, f"train.resume={killed_after_2}")
    train(resumed_cfg, tmp_path / "resumed")
    a = load_checkpoint(tmp_path / "unbroken" / "checkpoints" / "last.pt")
    b = load_checkpoint(tmp_path / "resumed" / "checkpoints" / "last.pt")
    assert a["iteration"] == b["iteration"] == 4
    for part in ("loss", "policy"):
        for key, value in a[part].items():
            assert torch.equal(value, b[part][key]), (part, key)
    assert a["curriculum"] == b["curriculum"]
    assert a["metrics"]["train/loss_objective"] == b["metrics"]["train/loss_objective"]
    # and training did change the weights, so the equality above is not vacuous
    first = load_checkpoint(tmp_path / "unbroken" / "checkpoints" / "iter_0000002.pt")
    assert any(not torch.equal(v, first["policy"][k]) for k, v in a["policy"].items())


def test_the_kl_bound_stops_the_epochs_and_the_adaptive_lr_follows_the_kl(tmp_path):
    """algorithm.target_kl: with a bound no update can stay under, each batch stops after the
    second minibatch step (the first is measured before any step, at KL 0); without it every
    planned step runs. lr_schedule=adaptive moves the lr by 1.5x per batch, down past twice
    train.desired_kl and up under half of it."""
    base = ["train.total_frames=512", "model.guidance_prior=true"]  # 4 batches of 4 x 2 minibatches
    train(make_cfg(*base, "algorithm.target_kl=1e-12"), tmp_path / "bounded")
    assert scalars(tmp_path / "bounded", "train/update_fraction") == [2 / 4] * 4
    train(make_cfg(*base), tmp_path / "free")
    assert scalars(tmp_path / "free", "train/update_fraction") == [1.0] * 4
    for desired, factor in ((1e-12, 1 / 1.5), (1.0, 1.5)):
        job = tmp_path / f"adaptive_{desired}"
        adaptive = ["train.lr_schedule=adaptive", f"train.desired_kl={desired}", "train.lr=1e-4"]
        train(make_cfg(*base, *adaptive), job)
        lrs = scalars(job, "train/lr")
        assert lrs == pytest.approx([1e-4 * factor ** (i + 1) for i in range(4)], rel=1e-6)


def test_a_critic_burn_in_leaves_the_actor_as_it_is_and_the_lr_waits(tmp_path):
    """train.critic_burn_in_frames: in the first 256 of 512 frames (2 of 4 batches) the actor's
    weights stay exactly as they were and the adaptive lr waits, while the critic's move; after
    the burn-in the actor learns. Without it the actor moves from the first batch."""
    base = ["train.total_frames=512", "train.checkpoint_every=1", "train.keep_checkpoints=4",
            "model.guidance_prior=true", "train.lr_schedule=adaptive", "train.desired_kl=1.0"]
    weights = {}
    for burn_in in (0, 256):
        job = tmp_path / f"burn_in_{burn_in}"
        train(make_cfg(*base, f"train.critic_burn_in_frames={burn_in}"), job)
        weights[burn_in] = [load_checkpoint(job / "checkpoints" / f"iter_{i:07d}.pt") for i in (1, 2, 3)]
        learns = scalars(job, "train/actor_learns")
        assert learns == ([1.0] * 4 if burn_in == 0 else [0.0, 0.0, 1.0, 1.0])
        lrs = scalars(job, "train/lr")  # x1.5 after each batch the actor learned in (KL < 0.5)
        assert lrs == pytest.approx([3e-4 * 1.5 ** sum(learns[: i + 1]) for i in range(4)], rel=1e-6)

    def same(a, b, part):
        return all(torch.equal(a[part][k], b[part][k]) for k in a[part])

    first, second, third = weights[256]
    assert same(first, second, "policy") and not same(first, second, "critic")
    assert not same(second, third, "policy")
    first, second, _ = weights[0]
    assert not same(first, second, "policy")


def test_an_annealed_std_falls_linearly_and_the_loss_samples_at_it(tmp_path):
    """model.explore_std_final: over 4 batches of 128 frames the std the next batch samples at is
    0.2 -> 0.02 linearly in frames (0.155, 0.11, 0.065, 0.02), the checkpointed actor holds it, and
    the loss reads the same tensor (its log-probabilities are the collecting policy's)."""
    from pursuit.training.builders import make_critic, make_env, make_loss, make_policy
    from pursuit.training.models import ResidualCommand
    from pursuit.training.train import set_exploration_std

    over = ["train.total_frames=512", "train.checkpoint_every=1", "train.keep_checkpoints=4",
            "model.guidance_prior=true", "model.explore_std=0.2", "model.explore_std_final=0.02"]
    job = tmp_path / "anneal"
    train(make_cfg(*over), job)
    assert scalars(job, "train/explore_std") == pytest.approx([0.155, 0.11, 0.065, 0.02])
    last = load_checkpoint(job / "checkpoints" / "iter_0000004.pt")["policy"]
    assert [float(v) for k, v in last.items() if k.endswith("std")] == pytest.approx([0.02])

    cfg = make_cfg(*over)
    env = make_env(cfg, 4)
    policy, critic = make_policy(cfg, env), make_critic(cfg, env)
    loss = make_loss(cfg, policy, critic)
    assert set_exploration_std(policy, cfg.model, 256, 512) == pytest.approx(0.11)
    stds = [v for k, v in loss.actor_network_params.flatten_keys().items() if k.endswith("std")]
    assert [float(v) for v in stds] == pytest.approx([0.11])
    assert [float(m.std) for m in policy.modules() if isinstance(m, ResidualCommand)] == pytest.approx([0.11])
    cfg.model.explore_std_final = None
    assert set_exploration_std(policy, cfg.model, 256, 512) is None


def test_the_burn_in_counts_from_the_last_promotion():
    from pursuit.training.curriculum import Curriculum
    from pursuit.training.train import critic_burn_in_end

    curriculum = Curriculum()
    assert critic_burn_in_end(curriculum, 0) == 0 and critic_burn_in_end(curriculum, 100) == 100
    curriculum.promotions = [(1_000, 2), (5_000, 3)]
    assert critic_burn_in_end(curriculum, 100) == 5_100 and critic_burn_in_end(curriculum, 0) == 0


FIXED = [("seed=7", "seed"), ("train.curriculum.start_stage=2", "train.curriculum.start_stage"),
         ("env.reward.lambda_col=2", "env.reward.lambda_col"), ("model.explore_std=0.5", "model.explore_std")]


@pytest.mark.parametrize(("override", "key"), FIXED)
def test_a_resume_refuses_what_it_cannot_apply(monkeypatch, capsys, tmp_path, override, key):
    """The weights, the curriculum and the random state of a checkpoint were made under its seed,
    its game and its model: an override of those on resume would be recorded without having
    happened (a seed-7 'resume' would be a copy of seed 0 named ours_lite_s7). One line, exit 2."""
    base = ["train.total_frames=256", "train.checkpoint_every=1", "model.guidance_prior=true"]
    train(make_cfg(*base), tmp_path / "first")
    ckpt = tmp_path / "first" / "checkpoints" / "last.pt"
    args = [*TINY, *base, "train.total_frames=512", override, f"train.resume={ckpt}",
            f"hydra.run.dir={tmp_path / 'resumed'}"]
    assert run_main(monkeypatch, *args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"trained with {key}=" in err[0] and "cannot change" in err[0], err
    # ... and the overrides a resume applies still run (the tanh's kernel among them: same function).
    assert run_main(monkeypatch, *TINY, *base, "train.total_frames=512", "train.lr=1e-3",
                    "model.fast_tanh=false", f"train.resume={ckpt}",
                    f"hydra.run.dir={tmp_path / 'applied'}") == 0


def test_an_lr_given_with_resume_takes_effect(tmp_path):
    """train.lr=... with train.resume: the optimiser, the schedule's base and the logged lr all use
    the new value (the run config and the checkpoint then say what the run did)."""
    base = ["train.total_frames=512", "train.checkpoint_every=2", "train.lr_schedule=linear"]
    train(make_cfg(*base, "train.lr=3e-4"), tmp_path / "first")
    at_2 = tmp_path / "first" / "checkpoints" / "iter_0000002.pt"
    metrics = train(make_cfg(*base, "train.lr=1e-3", f"train.resume={at_2}"), tmp_path / "resumed")
    payload = load_checkpoint(tmp_path / "resumed" / "checkpoints" / "last.pt")
    groups = payload["optimizer"]["param_groups"]
    assert all(g["initial_lr"] == 1e-3 for g in groups)
    assert payload["scheduler"]["base_lrs"] == [1e-3] * len(groups)
    # linear to 0.1 over the 4 iterations: after the 4th step the factor is 0.1 (3e-5 with the old lr)
    assert metrics["train/lr"] == pytest.approx(1e-3 * 0.1, rel=1e-6)


def test_gru_actor_trains_and_reloads(tmp_path):
    from pursuit.training.builders import policy_from_checkpoint

    train(make_cfg("model=gru", "model.gru_hidden=16", "train.minibatch_size=32"), tmp_path)
    payload = load_checkpoint(tmp_path / "checkpoints" / "last.pt")
    assert payload["compat"]["model"] == "gru" and math.isfinite(payload["metrics"]["train/loss_objective"])
    policy, cfg = policy_from_checkpoint(tmp_path / "checkpoints" / "last.pt")
    assert cfg.model.name == "gru"
    with pytest.raises(CheckpointError):
        from pursuit.training.builders import make_env

        policy_from_checkpoint(tmp_path / "checkpoints" / "last.pt",
                               env=make_env(make_cfg("baseline=full_obs"), 1, training=False))


def test_wandb_offline_run_is_grouped_and_named(monkeypatch, tmp_path):
    monkeypatch.setenv("WANDB_MODE", "offline")
    code = run_main(monkeypatch, *TINY, "logger=wandb", "seed=3", "train.total_frames=128",
                    f"hydra.run.dir={tmp_path}")
    assert code == 0
    runs = list((tmp_path / "wandb").glob("offline-run-*"))
    assert len(runs) == 1
    # the run name, its group, the job type, and a deep key of the full resolved config
    expected = [b"ours_lite_s3", b'"group":"ours_lite"', b'"job_type":"train"', b"time_limit_min"]
    # wandb's service process may still be flushing the run file after the run ends (seen on a
    # loaded machine): poll for a few seconds before judging its content.
    for _ in range(40):
        record = next(runs[0].glob("run-*.wandb")).read_bytes()  # offline: config and metrics live here
        if all(e in record for e in expected):
            break
        time.sleep(0.5)
    assert [e for e in expected if e not in record] == [], (len(record), record[:400])


@pytest.mark.parametrize("norm, stat", [("popart", "value_norm.debiasing_term"),
                                        ("running", "value_norm.count")])
def test_value_normalisers_train_and_update_their_statistics(tmp_path, norm, stat):
    train(make_cfg(f"algorithm.value_norm={norm}", "train.checkpoint_every=0"), tmp_path)
    payload = load_checkpoint(tmp_path / "checkpoints" / "last.pt")
    assert math.isfinite(payload["metrics"]["train/loss_critic"])
    assert float(payload["loss"][stat]) > 0  # the normaliser saw the value targets


def test_a_checkpoint_cuts_no_episode(tmp_path):
    """A checkpoint after every 8-step iteration: the episodes in flight at the last one are older
    than 8 steps (they ran through the earlier checkpoints), and resuming continues them."""
    base = ["train.rollout_steps=8", "train.checkpoint_every=1", "env.max_steps=60"]
    train(make_cfg(*base, "train.total_frames=640"), tmp_path / "a")
    last = load_checkpoint(tmp_path / "a" / "checkpoints" / "last.pt")
    assert last["iteration"] == 10 and int(last["episodes"]["env"]["game"]["step"].max()) > 8
    train(make_cfg(*base, "train.total_frames=704", f"train.resume={tmp_path / 'a'}"), tmp_path / "b")
    resumed = load_checkpoint(tmp_path / "b" / "checkpoints" / "last.pt")
    before, after = last["episodes"]["env"]["game"]["step"], resumed["episodes"]["env"]["game"]["step"]
    running = after > 8  # sub-envs whose episode did not end in the resumed iteration
    assert running.any() and torch.equal(after[running], before[running] + 8)


def test_the_visibility_gate_can_be_left_out_of_training():
    """train.curriculum.visibility_gate=false: the training env has no VisibilityGate and its
    guidance sees the sightings; the default keeps SPEC §7's gate."""
    from pursuit.training.builders import make_env
    from pursuit.transforms import VisibilityGate

    for flag, gated in (("true", True), ("false", False)):
        env = make_env(make_cfg(f"train.curriculum.visibility_gate={flag}", "env.stage=5"), 2)
        assert any(isinstance(t, VisibilityGate) for t in env.transform) is gated
        assert env.base_env.game.training_gate is gated
        env.close()


def test_a_run_whose_parameters_stop_being_finite_stops_on_one_line_and_saves_nothing_after(
        monkeypatch, capsys, tmp_path):
    """A backstop behind the skipped non-finite step: a run whose weights turned NaN anyway stops
    with one line naming the checkpoint to resume from, and writes no checkpoint of NaN weights
    (a diverged run of 2026-12-22 played out its budget on NaN and overwrote its good ones)."""
    import pursuit.training.train as train_module

    real = train_module.make_update
    first_checkpoint = tmp_path / "checkpoints" / "last.pt"

    def poisons_the_second_iteration(loss_module, *args, **kwargs):
        step = real(loss_module, *args, **kwargs)

        def update(minibatch):
            out = step(minibatch)
            if first_checkpoint.is_file():  # iteration 2 on: the first one's checkpoint is written
                with torch.no_grad():
                    next(loss_module.parameters()).fill_(float("nan"))
            return out

        return update

    monkeypatch.setattr(train_module, "make_update", poisons_the_second_iteration)
    code = run_main(monkeypatch, *TINY, "train.total_frames=4096", "train.checkpoint_every=1",
                    f"hydra.run.dir={tmp_path}")
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and "not finite" in err[-1] and "last.pt" in err[-1], err
    saved = load_checkpoint(tmp_path / "checkpoints" / "last.pt")
    assert saved["iteration"] == 1 and all(
        torch.isfinite(v).all() for v in saved["policy"].values() if torch.is_tensor(v))
