"""The Hydra config tree: every baseline composes to its SPEC §8 row; bad keys and values fail early."""

from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from hydra.core.config_store import ConfigStore
from hydra.errors import ConfigCompositionException, MissingConfigException

import pursuit.config as pc
import pursuit.config.checks as checks
from pursuit.env.layout import BLOCKS

CONF = str(Path(__file__).resolve().parent.parent / "conf")

# SPEC §8, typed out here as the independent reference: (actor obs dims, guidance, credit, loss, critic).
SPEC_BASELINES = {
    "ours_lite": (50, "geodesic", "cgca", "ippo", "decentralised"),
    "full_obs": (83, "geodesic", "cgca", "ippo", "decentralised"),
    "euclidean": (50, "euclidean", "cgca", "ippo", "decentralised"),
    "local_no_gate": (50, "geodesic", "no_gate", "ippo", "decentralised"),
    "ctde_mappo": (50, "geodesic", "cgca", "mappo", "centralised"),
}


def make(*overrides):
    with initialize_config_dir(config_dir=CONF, version_base=None):
        return compose("config", overrides=list(overrides))


def obs_dims(cfg) -> int:
    return sum(BLOCKS[name].size for name in pc.observation_blocks(cfg))


@pytest.mark.parametrize("name", sorted(SPEC_BASELINES))
def test_baseline_matches_spec_row(name):
    cfg = make(f"baseline={name}")
    checks.validate(cfg)
    dims, guidance, credit, loss, critic = SPEC_BASELINES[name]
    assert cfg.baseline.name == name
    assert (obs_dims(cfg), cfg.env.guidance, cfg.env.credit) == (dims, guidance, credit)
    assert (cfg.algorithm.name, cfg.algorithm.critic) == (loss, critic)


def test_every_baseline_file_is_known_or_a_config_only_ablation():
    from pursuit.baselines.registry import SCRIPTED

    files = {p.stem for p in (Path(CONF) / "baseline").glob("*.yaml")}
    assert set(SPEC_BASELINES) <= files
    for extra in files - set(SPEC_BASELINES) - set(SCRIPTED):
        cfg = make(f"baseline={extra}")
        checks.validate(cfg)
        assert cfg.baseline.name == extra


def registry_matches_config(name: str, cfg) -> None:
    """The baseline's registry entry says what its composed yaml sets."""
    from pursuit.baselines.registry import LEARNED, baselines

    entry = baselines()[name]
    assert cfg.baseline.name == name and cfg.env.guidance == entry.guidance, name
    if name in LEARNED and entry.blocks is not None:
        assert tuple(cfg.baseline.blocks) == entry.blocks, name
    else:
        assert cfg.baseline.blocks is None and cfg.baseline.profile == entry.profile, name
    if name in LEARNED:
        checks.validate(cfg)
        assert (cfg.env.credit, cfg.algorithm.name, cfg.algorithm.critic) == (
            entry.credit, entry.algorithm, entry.critic), name


def test_the_baseline_registry_and_the_baseline_configs_say_the_same():
    """One entry per conf/baseline yaml and one yaml per entry (but the code-only RANDOM), each
    composing to the entry's profile or blocks, guidance, and (learned) credit, loss and critic."""
    from pursuit.baselines.registry import LEARNED, SCRIPTED, baselines

    files = {p.stem for p in (Path(CONF) / "baseline").glob("*.yaml")}
    assert files == {n for n, b in baselines().items() if getattr(b, "config_file", True)}
    assert not set(LEARNED) & set(SCRIPTED)
    for name in sorted(files):
        registry_matches_config(name, make(f"baseline={name}"))
    # the registry's learned paper rows are SPEC §8's, typed out above
    assert [n for n, b in LEARNED.items() if b.paper_row] == list(SPEC_BASELINES)


def test_a_registry_entry_that_disagrees_with_its_yaml_is_caught():
    from dataclasses import replace

    from pursuit.baselines import registry

    good = registry.LEARNED["euclidean"]
    registry.LEARNED["euclidean"] = replace(good, credit="no_gate")
    try:
        with pytest.raises(AssertionError):
            registry_matches_config("euclidean", make("baseline=euclidean"))
    finally:
        registry.LEARNED["euclidean"] = good


def test_the_new_learned_baseline_of_docs_training_is_one_yaml_and_one_registry_entry(tmp_path):
    """docs/training.md's example, as written there: its yaml in a copy of conf/ and its entry in
    the registry make a baseline that validates, matches, trains (one tiny batch) and is named."""
    import re
    import shutil

    from hydra.core.global_hydra import GlobalHydra

    from pursuit.baselines import registry
    from pursuit.reporting.tables import display_name
    from pursuit.training.train import train

    doc = (Path(CONF).parent / "docs" / "training.md").read_text()
    section = doc[doc.index("### A new learned baseline"):]
    yaml_text = re.search(r"```yaml\n(.*?)```", section, re.S).group(1)
    entry_text = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    conf = tmp_path / "conf"
    shutil.copytree(CONF, conf)
    (conf / "baseline" / "euclidean_no_gate.yaml").write_text(yaml_text)
    entry = eval(entry_text, vars(registry))  # the docs' entry, comment line and all
    registry.LEARNED[entry.name] = entry
    try:
        GlobalHydra.instance().clear()
        with initialize_config_dir(config_dir=str(conf), version_base=None):
            cfg = compose("config", overrides=[f"baseline={entry.name}", "+experiment=tiny",
                                               "train.total_frames=1", "train.progress=false"])
        registry_matches_config(entry.name, cfg)
        assert (cfg.env.guidance, cfg.env.credit, obs_dims(cfg)) == ("euclidean", "no_gate", 50)
        assert display_name(entry.name) == "EUCLIDEAN-NO-GATE"
        metrics = train(cfg, tmp_path / "run")
        assert metrics["iteration"] == 1 and (tmp_path / "run" / "checkpoints" / "last.pt").is_file()
    finally:
        del registry.LEARNED[entry.name]


def test_the_registry_names_the_papers_rows_in_its_order():
    from pursuit.baselines.registry import PAPER_ORDERINGS, display_name, paper_rows
    from pursuit.reporting.tables import PAPER_MAIN, method_order

    assert [display_name(n) for n in paper_rows()] == list(PAPER_MAIN)
    assert method_order(["zz", "apf_pn", "guidance", "ctde_mappo", "ours_lite"]) == [
        "ours_lite", "ctde_mappo", "apf_pn", "guidance", "zz"]
    assert {n for pair in PAPER_ORDERINGS for n in pair} <= set(paper_rows())


@pytest.mark.parametrize("name", ["apf_pn", "apf_pn_g", "guidance"])
def test_scripted_baseline_is_refused(name):
    with pytest.raises(pc.ConfigError, match=f"baseline={name} is scripted"):
        checks.validate(make(f"baseline={name}"))


def test_config_only_ablation_drops_the_imu_block():
    cfg = make("baseline=lite_no_imu")
    assert "imu" not in pc.observation_blocks(cfg)
    assert obs_dims(cfg) == 50 - 3


def test_command_line_overrides_what_a_baseline_sets():
    cfg = make("baseline=ctde_mappo", "algorithm=ippo", "env.credit=no_gate")
    assert cfg.algorithm.name == "ippo" and cfg.env.credit == "no_gate"


def test_schemas_are_registered_for_every_group():
    repo = ConfigStore.instance().repo
    assert "pursuit_schema.yaml" in repo
    for group in ("env", "baseline", "algorithm", "model", "train", "logger", "eval"):
        assert "schema.yaml" in repo[group], group


def test_typo_and_wrong_type_fail_at_composition():
    with pytest.raises(ConfigCompositionException, match="train.lrr"):
        make("train.lrr=0.1")
    with pytest.raises(ConfigCompositionException, match="train.lr"):
        make("train.lr=fast")
    with pytest.raises(ConfigCompositionException, match="env.stagee"):
        make("env.stagee=2")
    with pytest.raises(MissingConfigException, match="baseline/nope"):
        make("baseline=nope")


@pytest.mark.parametrize(
    ("override", "key"),
    [
        ("train.lr=-0.001", "train.lr"),
        ("train.num_envs=0", "train.num_envs"),
        ("train.minibatch_size=999999", "train.minibatch_size"),
        ("algorithm.gamma=1.5", "algorithm.gamma"),
        ("algorithm.value_norm=magic", "algorithm.value_norm"),
        ("model.name=transformer", "model.name"),
        ("baseline.profile=tiny", "baseline.profile"),
        ("baseline.blocks=[lidar,wings]", "baseline.blocks"),
        ("train.curriculum.start_stage=4", "train.curriculum.start_stage"),
        ("logger.backend=mlflow", "logger.backend"),
        ("baseline.blocks=[lidar,target_dp]", "model.guidance_prior"),
        ("model.explore_std_final=0", "model.explore_std_final"),
        ("model.explore_std_final=0.01 model.min_std=0.01", "model.explore_std_final"),
    ],
)
def test_validate_names_the_bad_key(override, key):
    extra = {"start_stage": "train.curriculum.final_stage=3", "target_dp": "model.guidance_prior=true",
             "explore_std_final": "model.guidance_prior=true"}
    cfg = make(*override.split(), *[v for k, v in extra.items() if k in override])
    with pytest.raises(pc.ConfigError, match=key.replace(".", r"\.")) as info:
        checks.validate(cfg)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize(
    "override", ["env.evader_speed=nan", "env.evader_speed=inf", "train.lr=inf", "train.lr=nan",
                 "env.capture_radius=nan", "env.reward.lambda_col=-inf", "algorithm.gamma=nan"],
)
def test_non_finite_floats_are_refused_in_one_line(override):
    key, _ = override.split("=")
    with pytest.raises(pc.ConfigError, match=key.replace(".", r"\.") + ".*not a finite number") as info:
        checks.validate(make(override))
    assert "\n" not in str(info.value)


def test_non_finite_env_settings_are_refused_by_the_env_and_the_eval_app(capsys, tmp_path):
    from pursuit.env.config import EnvConfigError, resolve_env_config
    from pursuit.evaluation.eval import run_app

    with pytest.raises(EnvConfigError, match=r"env\.reward\.d0=inf"):
        resolve_env_config({"reward": {"d0": float("inf")}})
    rc = run_app(["baseline=apf_pn", "episodes=1", "seeds=1", "env.evader_speed=nan", "tracker.backend=none",
                  f"hydra.run.dir={tmp_path}"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "env.evader_speed=nan is not a finite number" in err[0]


def test_defaults_validate_and_schema_defaults_follow_the_env_config():
    cfg = make()
    checks.validate(cfg)
    from pursuit.env.config import EnvConfig

    assert cfg.env.max_steps == EnvConfig().max_steps and cfg.env.map == EnvConfig().map


def test_explore_experiment_is_config_only_and_the_coverage_term_is_the_training_default():
    from hydra import compose, initialize_config_dir

    from pursuit.env.config import EnvConfig
    from pursuit.training.train import CONF_DIR

    with initialize_config_dir(config_dir=CONF_DIR, version_base=None):
        plain = compose("config")
        explore = compose("config", overrides=["+experiment=explore"])
    assert plain.env.reward.lambda_explore == explore.env.reward.lambda_explore == 10.0
    assert EnvConfig().reward.lambda_explore == 0.0  # the env itself keeps the paper's equation
    assert explore.baseline.name == plain.baseline.name == "ours_lite"
    assert plain.train.lr_schedule == "constant"
    assert (explore.train.lr_schedule, explore.train.total_frames) == ("linear", 14_000_000)


LEARNED = ["ours_lite", "full_obs", "euclidean", "local_no_gate", "ctde_mappo"]


def test_paper_cpu_preset_composes_for_every_learned_baseline_with_one_reward():
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from pursuit.config.checks import validate
    from pursuit.training.train import CONF_DIR

    cfgs = {}
    with initialize_config_dir(config_dir=CONF_DIR, version_base=None):
        for name in LEARNED:
            cfgs[name] = compose("config", overrides=["+experiment=paper_cpu", f"baseline={name}"])
            validate(cfgs[name])
    rewards = {n: OmegaConf.to_container(c.env.reward) for n, c in cfgs.items()}
    assert all(r == rewards["ours_lite"] for r in rewards.values())
    assert rewards["ours_lite"]["lambda_explore"] == 0.0  # the paper's reward, for every baseline
    trains = {n: OmegaConf.to_container(c.train) for n, c in cfgs.items()}
    assert all(t == trains["ours_lite"] for t in trains.values())
    models = {n: OmegaConf.to_container(c.model) for n, c in cfgs.items()}
    assert all(m == models["ours_lite"] for m in models.values())
    assert models["ours_lite"]["prior_form"] == "action" and trains["ours_lite"]["total_frames"] == 8_000_000
    assert models["ours_lite"]["prior_brake"] and models["ours_lite"]["brake_residual"]
    assert trains["ours_lite"]["curriculum"]["final_stage"] == 5
    assert {float(c.algorithm.gamma) for c in cfgs.values()} == {0.99}  # one discount, IPPO and MAPPO
    assert {c.baseline.name for c in cfgs.values()} == set(LEARNED)
    assert cfgs["euclidean"].env.guidance == "euclidean" and cfgs["local_no_gate"].env.credit == "no_gate"
    assert all(c.env.collision == "shield" for c in cfgs.values())


def flat(tree, prefix=""):
    """{dotted key: leaf} of a nested container."""
    if not isinstance(tree, dict):
        return {prefix[:-1]: tree}
    return {k: v for key, sub in tree.items() for k, v in flat(sub, f"{prefix}{key}.").items()}


def test_chase_cpu_is_the_record_preset_plus_its_documented_choices():
    """+experiment=chase_cpu (the learning-signal preset, docs/spec.md §11) differs from the preset
    of record in exactly the keys its yaml documents, the same for every learned baseline and for
    OURS-LITE and FULL OBS alike."""
    from omegaconf import OmegaConf

    expected = {"train.total_frames": 2_500_000, "train.curriculum.start_stage": 5,
                "train.chase_starts.fraction": 0.5, "env.evader_policy": "geodesic",
                "env.reward.lambda_shape": 0.1, "model.prior": "apf_pn_g"}
    for name in ("ours_lite", "full_obs", "ctde_mappo"):
        record = flat(OmegaConf.to_container(make("+experiment=paper_cpu", f"baseline={name}")))
        chase = make("+experiment=chase_cpu", f"baseline={name}")
        checks.validate(chase)
        changed = {k: v for k, v in flat(OmegaConf.to_container(chase)).items() if record.get(k) != v}
        assert changed == expected, name




def test_one_registry_of_scripted_baselines_drives_the_config_the_evaluation_and_the_report():
    from pursuit.baselines.registry import SCRIPTED, ScriptedBaseline
    from pursuit.evaluation.policies import scripted_source
    from pursuit.reporting.tables import display_name

    assert set(SCRIPTED) >= {"apf_pn", "guidance"}
    for name, entry in SCRIPTED.items():
        with pytest.raises(pc.ConfigError, match="is scripted"):  # training refuses it
            checks.validate(make(f"baseline={name}") if name != "random" else make("baseline.name=random"))
        source = scripted_source(name)
        assert source.method == name and source.profile == entry.profile
        assert display_name(name) == entry.display
    # a new entry reaches the evaluation without another list to edit
    SCRIPTED["probe"] = ScriptedBaseline("probe", "PROBE", "lite", SCRIPTED["random"].make)
    try:
        assert scripted_source("probe").profile == "lite"
    finally:
        del SCRIPTED["probe"]
