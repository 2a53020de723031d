"""Suites, the batched episode loop, outputs and resume, and the pursuit-eval CLI's bad-input lines."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf
from tensordict import TensorDict
from torchrl.data import Bounded, Composite, Unbounded
from torchrl.envs import EnvBase

from pursuit.evaluation import metrics
from pursuit.evaluation.config import (
    EvalConfigError,
    Setting,
    register_configs,
    resolve_counts,
    suite_settings,
)
from pursuit.evaluation.eval import CONF_DIR, main
from pursuit.evaluation.evaluate import evaluate_suite, run_episodes
from pursuit.evaluation.policies import PolicySource, RandomPolicy, scripted_source

SPEC_SWEEPS = {  # SPEC §9, typed in by hand from the table
    "main": ("none", [None], 500, 3),
    "speed": ("evader_speed", [7.0, 7.5, 8.0, 8.5, 9.0, 9.5, 10.0], 200, 3),
    "yaw": ("yaw_rate_max", [0.8, 0.6, 0.4, 0.3, 0.2], 200, 3),
    "noise": ("noise_sigma", [0.0, 0.05, 0.10, 0.15, 0.20], 200, 3),
    "delay": ("action_delay", [0, 1, 2, 3], 200, 5),
    "zeroshot": ("map", ["canyon_0.08", "canyon_0.12", "canyon_0.16", "canyon_0.20", "canyon_0.24"], 200, 3),
    "evader": ("evader_policy", ["repulsive", "geodesic"], 200, 3),
}


def compose_eval(*overrides):
    register_configs()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
        return compose("eval", overrides=list(overrides))


@pytest.mark.parametrize("name", sorted(SPEC_SWEEPS))
def test_suite_resolves_to_spec_values(name):
    cfg = compose_eval(f"suite={name}")
    parameter, values, episodes, n_seeds = SPEC_SWEEPS[name]
    suite = cfg.suite
    assert suite.name == name and suite.parameter == parameter
    assert list(suite.sweep) == values
    assert suite.episodes == episodes and len(suite.seeds) == n_seeds == len(set(suite.seeds))
    assert suite.stage == 5 and suite.map == "stage5"
    settings = suite_settings(suite)
    assert len(settings) == len(values) == len({s.name for s in settings})
    if parameter in ("evader_speed", "yaw_rate_max", "map", "evader_policy"):
        assert [s.env_overrides[parameter] for s in settings] == values
    if parameter == "noise_sigma":
        assert [s.noise_sigma for s in settings] == values
    if parameter == "action_delay":
        assert [s.action_delay for s in settings] == values
    OmegaConf.to_container(cfg, resolve=True)


def test_command_line_overrides_episodes_seeds_and_env():
    cfg = compose_eval("suite=delay", "episodes=7", "seeds=2", "env.max_steps=50", "baseline=apf_pn")
    assert resolve_counts(cfg.suite, cfg.episodes, cfg.seeds) == (7, [0, 1])
    assert resolve_counts(cfg.suite, None, [4, 9]) == (200, [4, 9])
    assert cfg.env.max_steps == 50 and cfg.baseline.name == "apf_pn" and cfg.baseline.profile == "full"


def test_zero_episodes_and_empty_seeds_are_refused():
    cfg = compose_eval("suite=main")
    with pytest.raises(EvalConfigError, match="episodes must be a positive count"):
        resolve_counts(cfg.suite, 0, None)
    with pytest.raises(EvalConfigError, match="seeds is empty"):
        resolve_counts(cfg.suite, None, [])


class ScriptedEndsEnv(EnvBase):
    """Sub-env i ends at step 3(i+1), succeeding iff i is even; afterwards it keeps emitting random
    done flags and outcomes, which the evaluation must ignore. Reward 1 per agent per step."""

    def __init__(self, num_envs):
        super().__init__(batch_size=[num_envs])
        self.observation_spec = Composite(
            agents=Composite(observation=Unbounded((num_envs, 4, 83)), shape=(num_envs, 4)), shape=(num_envs,)
        )
        self.action_spec = Composite(
            agents=Composite(action=Bounded(-1, 1, (num_envs, 4, 4)), shape=(num_envs, 4)), shape=(num_envs,)
        )
        self.reward_spec = Composite(
            agents=Composite(reward=Unbounded((num_envs, 4, 1)), shape=(num_envs, 4)), shape=(num_envs,)
        )
        self.end_step = 3 * (torch.arange(num_envs) + 1)

    def _obs(self):
        return TensorDict({("agents", "observation"): torch.zeros(*self.batch_size, 4, 83)}, self.batch_size)

    def _reset(self, td):
        self.t = 0
        return self._obs()

    def _step(self, td):
        self.t += 1
        n = self.batch_size[0]
        ending = self.end_step == self.t
        after = self.end_step < self.t
        noise = torch.rand(n, generator=self.rng) < 0.5
        even = torch.arange(n) % 2 == 0
        success = torch.where(after, noise, ending & even)
        collision = torch.where(after, ~noise, ending & ~even)
        out = self._obs()
        out.update({
            ("agents", "reward"): torch.ones(n, 4, 1),
            "done": (ending | (after & noise)).unsqueeze(-1),
            "terminated": (ending | (after & noise)).unsqueeze(-1),
            ("info", "success"): success.unsqueeze(-1), ("info", "clean_success"): success.unsqueeze(-1),
            ("info", "collision"): collision.unsqueeze(-1),
            ("info", "timeout"): torch.zeros(n, 1, dtype=torch.bool),
        })  # fmt: skip
        return out

    def _set_seed(self, seed):
        self.rng = torch.Generator().manual_seed(int(seed))


def fake_source():
    config = OmegaConf.create({"env": {"max_steps": 40, "dt": 0.1, "map": "none", "stage": 5}})
    return PolicySource("fake", "full", config, lambda env, cfg: RandomPolicy((env.batch_size[0], 4, 4)), {})


def test_each_sub_env_plays_exactly_one_episode():
    env = ScriptedEndsEnv(6)
    env.set_seed(0)
    out = run_episodes(env, RandomPolicy((6, 4, 4)), max_steps=40, check_every=1)
    assert out["steps"].tolist() == [3, 6, 9, 12, 15, 18]
    assert out["success"].tolist() == [True, False] * 3
    assert out["collision"].tolist() == [False, True] * 3
    assert out["return"].tolist() == [3.0, 6.0, 9.0, 12.0, 15.0, 18.0]


def test_suite_outputs_and_resume(tmp_path):
    cfg = compose_eval("suite=speed", "suite.sweep=[7.0,8.0]")
    built = []

    def factory(env_cfg, setting, n):
        built.append((setting.name, env_cfg.evader_speed, n))
        return ScriptedEndsEnv(n)

    kwargs = dict(episodes=4, seeds=2, env_factory=factory, stats={"n_boot": 50}, log=lambda s: None)
    summaries = evaluate_suite(fake_source(), cfg.suite, tmp_path, **kwargs)
    assert built == [("evader_speed=7.0", 7.0, 4), ("evader_speed=8.0", 8.0, 4)]
    assert list(summaries) == ["evader_speed=7.0", "evader_speed=8.0"]
    table = metrics.read_csv(tmp_path / "episodes.csv")
    assert len(table["seed"]) == 2 * 2 * 4 and set(table["seed"].tolist()) == {0, 1}
    np.testing.assert_allclose(
        table["time_to_capture"][table["success"]], table["steps"][table["success"]] * 0.1
    )
    for name in summaries:
        s = json.loads((tmp_path / "settings" / name / "summary.json").read_text())
        assert s["metrics"]["success"]["mean"] == 0.5 and s["setting"] == name and s["method"] == "fake"
    # Resume: delete one setting's summary and one seed file; only that seed is re-run.
    (tmp_path / "settings" / "evader_speed=8.0" / "summary.json").unlink()
    (tmp_path / "settings" / "evader_speed=8.0" / "seed_1.csv").unlink()
    built.clear()
    again = evaluate_suite(fake_source(), cfg.suite, tmp_path, **kwargs)
    assert built == [("evader_speed=8.0", 8.0, 4)]
    assert again == summaries
    with pytest.raises(EvalConfigError, match="holds an evaluation with episodes=4"):
        evaluate_suite(fake_source(), cfg.suite, tmp_path, **{**kwargs, "episodes": 5})


def test_profile_mismatch_is_refused(tmp_path):
    cfg = compose_eval("suite=main", "suite.profile=lite")
    with pytest.raises(EvalConfigError, match="requires observation profile 'lite'"):
        evaluate_suite(scripted_source("apf_pn"), cfg.suite, tmp_path, episodes=2, seeds=1)


@pytest.mark.parametrize(
    "args, message",
    [
        (["suite=nope", "baseline=apf_pn"], "unknown suite 'nope'"),
        (["suite=main", "baseline=apf_pn", "episodes=0"], "episodes must be a positive count"),
        (["suite=main"], "nothing to evaluate"),
        (["suite=main", "checkpoint=/does/not/exist.pt"], "is not a checkpoint file"),
        (["suite=main", "baseline=apf_pn", "episods=3"], "episods"),
        (["suite=main", "baseline=ours_lite"], "not a scripted policy"),
    ],
)
def test_cli_bad_input_gives_one_line_and_exit_2(tmp_path, capsys, args, message):
    code = main([*args, f"hydra.run.dir={tmp_path}", "tracker.backend=none"])
    assert code == 2
    lines = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(lines) == 1 and message in lines[0], lines


def test_console_script_reports_an_unknown_suite_in_one_line(tmp_path):
    proc = subprocess.run(
        [str(Path(sys.executable).parent / "pursuit-eval"), "suite=nope", "baseline=apf_pn"],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
    )
    assert proc.returncode == 2
    assert (
        proc.stderr.strip()
        == "pursuit-eval: unknown suite 'nope'; use one of delay, evader, main, noise, speed, yaw, zeroshot"
    )


def tiny_training_config():
    from pursuit.config import register_configs as register_train_configs

    register_train_configs()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
        return compose("config", overrides=[
            "env.map=tiny", "env.max_steps=60", "logger=csv", "train.num_envs=4", "train.rollout_steps=8",
            "train.total_frames=32", "train.minibatch_size=32", "train.num_epochs=1", "train.progress=false",
            "model.actor_cells=[16]", "model.critic_cells=[16]",
            "train.curriculum.start_stage=1", "train.curriculum.final_stage=1",
        ])  # fmt: skip


def test_end_to_end_train_evaluate_report(tmp_path, capsys):
    pytest.importorskip("pursuit.world.sensing", reason="the env needs pursuit.world.sensing")
    from pursuit.reporting.report import main as report_main
    from pursuit.training.train import train

    train(tiny_training_config(), tmp_path / "train")
    checkpoint = tmp_path / "train" / "checkpoints" / "last.pt"
    assert checkpoint.is_file()
    common = [
        "suite=speed",
        "suite.sweep=[3.0,4.0]",
        "suite.map=tiny",
        "suite.stage=1",
        "episodes=3",
        "seeds=2",
        "env.max_steps=60",
        "stats.n_boot=50",
    ]
    eval_dir = tmp_path / "multirun" / "0"
    args = [f"checkpoint={checkpoint}", *common, f"hydra.run.dir={eval_dir}", "tracker.backend=wandb"]
    assert main(args) == 0
    assert (
        main(
            [
                "baseline=apf_pn",
                *common,
                f"hydra.run.dir={tmp_path / 'multirun' / '1'}",
                "tracker.backend=csv",
            ]
        )
        == 0
    )
    summary = json.loads((eval_dir / "summary.json").read_text())
    assert list(summary["settings"]) == ["evader_speed=3.0", "evader_speed=4.0"]
    assert summary["meta"]["method"] == "ours_lite" and summary["meta"]["profile"] == "lite"
    table = metrics.read_csv(eval_dir / "episodes.csv")
    assert len(table["seed"]) == 2 * 2 * 3 and (table["steps"] <= 60).all()
    assert list((eval_dir / "tracker").rglob("*.wandb")), "offline wandb run expected"
    # A lite checkpoint on a suite that requires the full profile: one line, exit 2.
    capsys.readouterr()
    assert (
        main(
            [
                f"checkpoint={checkpoint}",
                *common,
                "suite.profile=full",
                f"hydra.run.dir={tmp_path / 'x'}",
                "tracker.backend=none",
            ]
        )
        == 2
    )
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(err) == 1 and "requires observation profile 'full'" in err[0]

    assert report_main([
        str(tmp_path / "multirun"), "--out", str(tmp_path / "report"), "--n-boot", "50",
        "--episode-map", "tiny", "--episode-steps", "40",
    ]) == 0  # fmt: skip
    report = (tmp_path / "report" / "report.md").read_text()
    # One rendered episode per method, embedded, and the training run's curves.
    for method in ("ours_lite", "apf_pn"):
        for name in ("z_slices.png", "trajectory_3d.png", "episode.gif"):
            assert (tmp_path / "report" / "episodes" / method / name).stat().st_size > 1000
            assert f"episodes/{method}/{name}" in report
    assert "![training curves](training_curves_ours_lite.png)" in report
    assert (tmp_path / "report" / "training_curves_ours_lite.png").stat().st_size > 1000
    assert "## Sweep: speed" in report and "OURS-LITE" in report and "APF+PN" in report
    assert (tmp_path / "report" / "speed.png").stat().st_size > 1000
    marl = json.loads((tmp_path / "report" / "marl_eval.json").read_text())
    assert set(marl["pursuit"]["speed-evader_speed=3.0"]) == {"OURS-LITE", "APF+PN"}


def _tiny_eval_env_factory(source=None, action_delay: int = 0, noise_sigma: float = 0.0, **env):
    from pursuit.evaluation.evaluate import make_eval_env

    source = source or scripted_source("apf_pn")
    env_cfg = OmegaConf.merge(source.env_config, {"map": "tiny", "stage": 1, "max_steps": 160, **env})
    setting = Setting("test", None, {}, noise_sigma=noise_sigma, action_delay=action_delay)
    built = []

    def factory(n):
        built.append(n)
        return make_eval_env(source.config, env_cfg, setting, n)

    return factory, source.make_policy(factory(1), env_cfg), built


def _untrained_gru_source(directory: Path) -> PolicySource:
    from test_export import save_untrained_checkpoint  # tests/ is on sys.path (pytest's rootdir)

    from pursuit.evaluation.policies import checkpoint_source

    path = save_untrained_checkpoint(directory, "model=gru", "model.gru_hidden=16", "model.actor_cells=[16]")
    return checkpoint_source(str(path))


@pytest.mark.parametrize("policy", ["apf_pn", "gru"])
def test_compaction_continues_the_running_episodes_exactly(policy, tmp_path):
    """With nothing random after the reset (the geodesic evader, greedy actions), moving the running
    episodes to ever smaller envs must leave every episode's outcome as the full batch plays it:
    the game state, the action delay's ring, a GRU's hidden state and the outcome slots all move."""
    from pursuit.evaluation.evaluate import reseed

    source = _untrained_gru_source(tmp_path) if policy == "gru" else None
    factory, actor, built = _tiny_eval_env_factory(source, action_delay=2, evader_policy="geodesic")
    outcomes, recorded = [], []
    for rebuild in (None, factory):
        env = factory(40)
        reseed(env, 3)
        played, nearest = torch.zeros(40, dtype=torch.long), torch.zeros(40, dtype=torch.float64)

        def record(t, env, rows, running, ended, played=played, nearest=nearest):
            # the per-step hook sees the env now playing and each of its sub-envs' outcome slot
            played[rows] += running.long()
            nearest[rows] += torch.where(running, env.base_env.state.dist.amin(-1).double(), 0.0)

        outcomes.append(run_episodes(env, actor, 160, check_every=4, rebuild=rebuild, min_envs=1,
                                     on_step=record))
        recorded.append((played, nearest))
    full, compacted = outcomes
    for played, _ in recorded:  # the hook followed every episode to its end, in its own slot
        assert torch.equal(played, full["steps"])
    torch.testing.assert_close(recorded[0][1], recorded[1][1], atol=1e-3, rtol=0)
    for key in full:
        if key == "return":
            # The same episodes, but a float32 product's rounding may depend on the batch's size
            # (the BLAS kernel's blocking; seen with APF+PN's straight-line guidance): returns
            # agree to 1e-5, every outcome and step count exactly.
            torch.testing.assert_close(full[key], compacted[key], atol=1e-5, rtol=0)
        else:
            assert torch.equal(full[key], compacted[key]), key
    assert len(built) > 3, f"compaction never moved the episodes: {built}"  # the 1 + 2 builds above
    steps = full["steps"]
    assert steps.min() < steps.max() / 2, "the episodes must end at different steps"


def test_every_per_env_buffer_is_declared_for_compaction():
    """A transform buffer whose shape follows the number of sub-envs must be in its
    `per_env_buffers`, or compaction would carry it over unsliced."""
    from pursuit.training.builders import make_env

    factory, _, _ = _tiny_eval_env_factory(action_delay=1, noise_sigma=0.1)
    train_cfg = tiny_training_config()
    shapes, declared = [{}, {}], set()
    for shape_of, n in zip(shapes, (3, 5), strict=True):
        for env in (factory(n), make_env(train_cfg, n, "cpu", training=True)):  # eval stack; the gate
            env.rollout(2)
            for t in env.transform:
                declared |= {(type(t).__name__, b) for b in getattr(t, "per_env_buffers", ())}
                for name, buf in t.named_buffers(recurse=False):
                    shape_of[(type(t).__name__, name)] = None if buf is None else tuple(buf.shape)
    varying = {key for key, shape in shapes[0].items() if shapes[1][key] != shape}
    assert {("ActionDelay", "ring"), ("VisibilityGate", "steps")} <= varying, varying
    assert varying <= declared, f"undeclared per-env buffers: {sorted(varying - declared)}"
