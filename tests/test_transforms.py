"""Tests of pursuit.transforms against a scripted fake env and (when it imports) the real PursuitEnv.

References are independent of the code under test: SPEC §4's index table is written out here, and
the expected delayed actions / gate states are computed by plain Python loops.
"""

from __future__ import annotations

import itertools

import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st
from tensordict import TensorDict
from torchrl.collectors import Collector
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase, TransformedEnv
from torchrl.envs.transforms import CatFrames, Compose
from torchrl.envs.utils import check_env_specs

from pursuit.transforms import (
    ActionDelay,
    ObservationMask,
    ObservationNoise,
    TransformConfigError,
    VisibilityGate,
)

OBS, ACT, APPLIED = ("agents", "observation"), ("agents", "action"), ("agents", "applied_action")
# SPEC §4, copied by hand on purpose: the tests must not read the layout table they check.
SPEC_BLOCKS = {
    "lidar": (0, 26), "target_dp": (26, 29), "target_dv": (29, 32), "self_v": (32, 35),
    "self_a": (35, 38), "imu": (38, 41), "teammates": (41, 65), "guidance": (65, 68),
    "agent_id": (68, 72), "mode": (72, 73), "delay": (73, 74), "slot": (74, 81), "encirclement": (81, 83),
}  # fmt: skip
LITE = list(range(0, 41)) + list(range(65, 74))
TARGET = [26, 27, 28, 29, 30, 31, 72, 73]
# What the gate withholds: the target channels and the sighting-derived slot and encirclement blocks.
GATED = TARGET + list(range(74, 83))
DISCRETE = [68, 69, 70, 71, 72]  # agent ID one-hot and mode
CHANNEL_VALUES = torch.arange(83, dtype=torch.float32)  # channel i holds i in the fake observation


class FakePursuitEnv(EnvBase):
    """The PursuitEnv key contract with scripted dynamics.

    Observation channel i is the constant i; ``("agents", "applied_action")`` echoes the action the
    env received; sub-env e ends its episode after ``episode_lengths[e]`` steps; its explored ratio
    is ``explore_rates[e] * episode step``.
    """

    def __init__(self, num_envs=3, episode_lengths=None, explore_rates=None, bounded=False, device="cpu"):
        super().__init__(batch_size=[num_envs], device=device)
        e = num_envs
        self.episode_lengths = torch.tensor(episode_lengths or [10_000] * e, device=device)
        self.explore_rates = torch.tensor(explore_rates or [0.0] * e, device=device)
        obs = (
            Bounded(-100.0, 100.0, (e, 4, 83), device=device)
            if bounded
            else Unbounded((e, 4, 83), device=device)
        )
        self.full_observation_spec = Composite(
            agents=Composite(
                observation=obs, applied_action=Unbounded((e, 4, 4), device=device), shape=(e, 4)
            ),
            state=Unbounded((e, 338), device=device),
            info=Composite(explored_ratio=Unbounded((e, 1), device=device), shape=(e,)),
            shape=(e,),
        )
        self.full_action_spec = Composite(
            agents=Composite(action=Bounded(-1.0, 1.0, (e, 4, 4), device=device), shape=(e, 4)), shape=(e,)
        )
        self.full_reward_spec = Composite(
            agents=Composite(reward=Unbounded((e, 4, 1), device=device), shape=(e, 4)), shape=(e,)
        )
        flag = Categorical(2, (e, 1), dtype=torch.bool, device=device)
        self.full_done_spec = Composite(
            done=flag, terminated=flag.clone(), truncated=flag.clone(), shape=(e,)
        )
        self.t = torch.zeros(e, dtype=torch.long, device=device)

    def _output(self, applied, terminated):
        e = self.batch_size[0]
        explored = (self.t.float() * self.explore_rates).unsqueeze(-1)
        return TensorDict(
            {
                "agents": TensorDict(
                    observation=CHANNEL_VALUES.to(self.device).expand(e, 4, 83).clone(),
                    applied_action=applied,
                    batch_size=(e, 4),
                ),
                "state": torch.arange(338, dtype=torch.float32, device=self.device).expand(e, 338).clone(),
                "info": {"explored_ratio": explored},
                "done": terminated.clone(),
                "terminated": terminated,
                "truncated": torch.zeros_like(terminated),
            },
            batch_size=self.batch_size,
            device=self.device,
        )

    def _reset(self, tensordict):
        reset = None if tensordict is None else tensordict.get("_reset", None)
        reset = torch.ones_like(self.t, dtype=torch.bool) if reset is None else reset.reshape(-1)
        self.t = torch.where(reset, 0, self.t)
        e = self.batch_size[0]
        zeros = torch.zeros(e, 4, 4, device=self.device)
        return self._output(zeros, torch.zeros(e, 1, dtype=torch.bool, device=self.device))

    def _step(self, tensordict):
        self.t = self.t + 1
        out = self._output(tensordict.get(ACT).clone(), (self.t >= self.episode_lengths).unsqueeze(-1))
        out.set(("agents", "reward"), torch.zeros(*self.batch_size, 4, 1, device=self.device))
        return out

    def _set_seed(self, seed):
        return seed


def make_env(*transforms, **fake):
    return TransformedEnv(FakePursuitEnv(**fake), Compose(*transforms))


def one_line_error(excinfo):
    message = str(excinfo.value)
    assert "\n" not in message and isinstance(excinfo.value, ValueError)
    return message


# ---------------------------------------------------------------- ObservationMask


@pytest.mark.parametrize("bounded", [False, True])
def test_mask_lite_keeps_spec_channels_by_value(bounded):
    env = make_env(ObservationMask("lite"), bounded=bounded)
    obs = env.reset()[OBS]
    assert obs.shape == (3, 4, 50)
    assert torch.equal(obs, torch.tensor(LITE, dtype=torch.float32).expand(3, 4, 50))
    dropped = set(range(83)) - set(obs[0, 0].long().tolist())
    assert dropped == set(range(41, 65)) | set(range(74, 83))
    assert env.observation_spec[OBS].shape == (3, 4, 50)
    assert env.observation_spec["state"].shape == (3, 338)
    assert torch.equal(env.reset()["state"][0], torch.arange(338, dtype=torch.float32))
    check_env_specs(env, seed=0)


def test_mask_full_is_identity():
    obs = make_env(ObservationMask("full")).reset()[OBS]
    assert torch.equal(obs, CHANNEL_VALUES.expand(3, 4, 83))


@given(st.sets(st.sampled_from(sorted(SPEC_BLOCKS)), min_size=1))
def test_mask_block_lists_keep_exactly_their_channels(blocks):
    expected = sorted(i for b in blocks for i in range(*SPEC_BLOCKS[b]))
    # Any order of names gives the layout order.
    out = ObservationMask(sorted(blocks, reverse=True))(
        TensorDict({OBS: CHANNEL_VALUES.expand(2, 4, 83)}, [2])
    )
    assert out[OBS][0, 0].long().tolist() == expected


def test_mask_config_ablation_lite_minus_imu():
    lite_minus_imu = [b for b in ("lidar", "target_dp", "target_dv", "self_v", "self_a", "guidance",
                                  "agent_id", "mode", "delay")]  # fmt: skip
    env = make_env(ObservationMask(lite_minus_imu))
    assert env.reset()[OBS][0, 0].long().tolist() == [i for i in LITE if not 38 <= i < 41]
    check_env_specs(env, seed=0)


def test_masks_intersect():
    env = make_env(ObservationMask("lite"), ObservationMask(["lidar", "teammates", "guidance"]))
    assert env.reset()[OBS][0, 0].long().tolist() == list(range(26)) + [65, 66, 67]


@pytest.mark.parametrize("bad", ["liteish", ["lidar", "imu_x"], []])
def test_mask_bad_profile_is_one_clear_line(bad):
    with pytest.raises(TransformConfigError) as excinfo:
        ObservationMask(bad)
    message = one_line_error(excinfo)
    if bad:
        assert ("liteish" in message) or ("imu_x" in message)


# ---------------------------------------------------------------- ObservationNoise


def _noise_rollout(noise_first=True, sigma=0.1, seed=0, num_envs=128, steps=10, **noise_kwargs):
    noise = ObservationNoise(sigma, seed=seed, **noise_kwargs)
    torch.manual_seed(0)
    return make_env(noise, num_envs=num_envs).rollout(steps)


def test_noise_std_is_sigma_on_continuous_channels_and_zero_elsewhere():
    sigma = 0.15
    data = _noise_rollout(sigma=sigma)
    diff = torch.cat([data[OBS], data[("next", *OBS)]], 1).reshape(-1, 83) - CHANNEL_VALUES  # 11264 draws
    continuous = [i for i in range(83) if i not in DISCRETE]
    std = diff[:, continuous].std(0)
    assert torch.all((std - sigma).abs() < 0.05 * sigma), std
    assert torch.all(diff[:, continuous].mean(0).abs() < 0.05 * sigma)
    assert torch.all(diff[:, DISCRETE] == 0)
    assert torch.equal(data["state"][0, 0], torch.arange(338, dtype=torch.float32))


@given(
    sigma=st.floats(0.01, 0.3),
    blocks=st.sets(st.sampled_from([b for b in SPEC_BLOCKS if b not in ("agent_id", "mode")]), min_size=1),
    seed=st.integers(0, 2**31 - 1),
)
def test_noise_touches_only_named_blocks(sigma, blocks, seed):
    noise = ObservationNoise(sigma, blocks=sorted(blocks), seed=seed)
    out = noise(TensorDict({OBS: torch.zeros(256, 4, 83)}, [256]))[OBS].reshape(-1, 83)
    named = sorted(i for b in blocks for i in range(*SPEC_BLOCKS[b]))
    others = [i for i in range(83) if i not in named]
    assert torch.all(out[:, others] == 0)
    assert torch.all((out[:, named].std(0) - sigma).abs() < 0.15 * sigma)  # 1024 draws per channel


def test_noise_same_seed_same_values_other_seed_different():
    a, b = _noise_rollout(seed=3, num_envs=4), _noise_rollout(seed=3, num_envs=4)
    c = _noise_rollout(seed=4, num_envs=4)
    assert torch.equal(a[("next", *OBS)], b[("next", *OBS)]) and torch.equal(a[OBS], b[OBS])
    assert not torch.equal(a[("next", *OBS)], c[("next", *OBS)])
    noise = ObservationNoise(0.1, seed=5)
    first = noise(TensorDict({OBS: torch.zeros(2, 4, 83)}, [2]))[OBS]
    noise.reseed()
    assert torch.equal(first, noise(TensorDict({OBS: torch.zeros(2, 4, 83)}, [2]))[OBS])


@pytest.mark.parametrize("blocks", [["agent_id"], ["mode", "lidar"], ["nope"]])
def test_noise_rejects_discrete_or_unknown_blocks(blocks):
    with pytest.raises(TransformConfigError) as excinfo:
        ObservationNoise(0.1, blocks=blocks)
    one_line_error(excinfo)


def test_noise_on_bounded_spec_widens_it():
    env = make_env(ObservationNoise(0.1), bounded=True)
    assert isinstance(env.observation_spec[OBS], Unbounded)
    check_env_specs(env, seed=0)


# ---------------------------------------------------------------- ActionDelay


def _drive(env, chosen):
    """Step like a collector (step_and_maybe_reset); return applied actions and episode step indices."""
    td = env.reset()
    steps_in_episode = torch.zeros(env.batch_size[0], dtype=torch.long)
    applied, episode_step = [], []
    for action in chosen:
        td.set(ACT, action)
        out, td = env.step_and_maybe_reset(td)
        assert torch.equal(out[ACT], action)  # the rollout keeps the chosen action
        applied.append(out[("next", *APPLIED)])
        episode_step.append(steps_in_episode.clone())
        done = out["next", "done"].reshape(-1)
        steps_in_episode = torch.where(done, 0, steps_in_episode + 1)
    return torch.stack(applied), torch.stack(episode_step)


@given(
    k=st.integers(0, 3),
    lengths=st.lists(st.integers(1, 6), min_size=3, max_size=3),
    seed=st.integers(0, 1000),
)
def test_action_delay_exact_sequences_with_partial_resets(k, lengths, seed):
    env = make_env(ActionDelay(k), episode_lengths=lengths)
    chosen = torch.rand(14, 3, 4, 4, generator=torch.Generator().manual_seed(seed)) * 2 - 1
    applied, episode_step = _drive(env, chosen)
    for e in range(3):
        for t in range(14):
            if episode_step[t, e] >= k:
                expected = chosen[t - k, e]
            else:
                expected = torch.zeros(4, 4)  # neutral: zero velocity, zero yaw rate
            assert torch.equal(applied[t, e], expected), (k, e, t)


def test_action_delay_clone_has_its_own_history():
    delay = ActionDelay(1)
    env = make_env(delay)
    td = env.reset()
    td.set(ACT, torch.full((3, 4, 4), 0.5))
    env.step(td)
    clone_env = make_env(delay.clone())
    td = clone_env.reset()
    td.set(ACT, torch.full((3, 4, 4), -0.5))
    assert torch.all(clone_env.step(td)[("next", *APPLIED)] == 0)
    td.set(ACT, torch.full((3, 4, 4), 0.25))
    assert torch.all(env.step(td)[("next", *APPLIED)] == 0.5)  # the original's history is intact


def test_action_delay_bad_steps():
    for bad in (-1, 1.5, True):
        with pytest.raises(TransformConfigError) as excinfo:
            ActionDelay(bad)
        one_line_error(excinfo)


# ---------------------------------------------------------------- VisibilityGate


def _gate_reference(rates, lengths, tau, timeout, steps):
    """Per step and sub-env, whether the gate is open on the step's output and on the observation
    the policy sees next (the reset one where the episode ended). A plain reference loop."""
    t = [0] * len(rates)
    on_output, on_next = [], []
    for _ in range(steps):
        out_row, next_row = [], []
        for e in range(len(rates)):
            t[e] += 1
            is_open = rates[e] * t[e] > tau or t[e] >= timeout
            out_row.append(is_open)
            if t[e] >= lengths[e]:
                t[e] = 0
                is_open = timeout == 0  # explored ratio 0 and step 0 on the reset observation
            next_row.append(is_open)
        on_output.append(out_row)
        on_next.append(next_row)
    return torch.tensor(on_output), torch.tensor(on_next)


@pytest.mark.parametrize(
    "profile, layout",
    [(None, list(range(83))), ("lite", LITE), (["mode", "lidar"], list(range(26)) + [72])],
)
def test_gate_zero_before_threshold_passthrough_after_per_env(profile, layout):
    rates, lengths, tau, timeout = [0.07, 0.0, 0.3, 0.0], [100, 100, 4, 3], 0.5, 10
    before = [] if profile is None else [ObservationMask(profile)]
    env = make_env(*before, VisibilityGate(tau, timeout_steps=timeout), num_envs=4,
                   episode_lengths=lengths, explore_rates=rates)  # fmt: skip
    open_on_output, open_on_next = _gate_reference(rates, lengths, tau, timeout, 14)
    is_target = torch.tensor([c in GATED for c in layout])
    ungated = torch.tensor(layout, dtype=torch.float32).expand(4, -1)
    gated = ungated.masked_fill(is_target, 0)

    def check(obs, is_open, where):
        for e in range(4):
            assert torch.equal(obs[e], ungated if is_open[e] else gated), (where, e)

    td = env.reset()
    check(td[OBS], [False] * 4, "reset")
    for t in range(14):
        td.set(ACT, torch.zeros(4, 4, 4))
        out, td = env.step_and_maybe_reset(td)
        check(out[("next", *OBS)], open_on_output[t], ("output", t))
        check(td[OBS], open_on_next[t], ("next", t))
    # the timeout opened sub-env 1 (explored ratio 0): closed on step timeout-1, open on step timeout
    assert not open_on_output[timeout - 2, 1] and open_on_output[timeout - 1, 1]
    assert open_on_output[:, 0].tolist().index(True) == 7  # 0.07 * 8 > 0.5
    assert not open_on_next[:, 3].any()  # resets every 3 steps, never explores
    check_env_specs(env, seed=0)


def test_gate_opens_only_when_the_ratio_exceeds_tau():
    env = make_env(VisibilityGate(0.5, timeout_steps=None), num_envs=1, explore_rates=[0.25])
    td = env.reset()
    opened = []
    for _ in range(4):
        td.set(ACT, torch.zeros(1, 4, 4))
        td = env.step(td)["next"]
        opened.append(bool(td[OBS][0, 0, 26] != 0))
    assert opened == [False, False, True, True]  # 0.25 * 2 == 0.5 exactly is not past tau


def test_gate_none_is_passthrough_and_tau_is_settable():
    gate = VisibilityGate(None)
    env = make_env(gate, explore_rates=[0.2, 0.2, 0.2])
    assert torch.equal(env.reset()[OBS], CHANNEL_VALUES.expand(3, 4, 83))
    gate.tau = 0.9
    assert torch.all(env.reset()[OBS][..., GATED] == 0)
    gate.tau = 0.1
    td = env.reset()
    td.set(ACT, torch.zeros(3, 4, 4))
    assert torch.equal(
        env.step(td)[("next", *OBS)], CHANNEL_VALUES.expand(3, 4, 83)
    )  # 0.2 > 0.1 after a step
    with pytest.raises(TransformConfigError) as excinfo:
        gate.tau = 1.5
    one_line_error(excinfo)


# ---------------------------------------------------------------- composition

ALL = (
    lambda: ObservationMask("lite"),
    lambda: ObservationNoise(0.1, seed=7),
    lambda: VisibilityGate(0.5, timeout_steps=5),
    lambda: ActionDelay(2),
)
FAKE = dict(num_envs=4, episode_lengths=[3, 5, 100, 7], explore_rates=[0.3, 0.0, 0.05, 0.2])


def test_every_order_gives_the_same_rollout():
    reference = None
    for order in itertools.permutations(range(4)):
        env = make_env(*(ALL[i]() for i in order), **FAKE)
        torch.manual_seed(0)
        data = env.rollout(9, break_when_any_done=False)
        if reference is None:
            reference = data
            assert data[OBS].shape == (4, 9, 4, 50)
        else:
            for key in (OBS, ("next", *OBS), ("next", *APPLIED), ACT):
                assert torch.equal(data[key], reference[key]), (order, key)


def test_channels_are_found_through_nested_envs_and_composes():
    flat = make_env(ObservationMask("lite"), ObservationNoise(0.1, seed=2), VisibilityGate(0.5), **FAKE)
    inner = make_env(Compose(ObservationMask("lite")), **FAKE)
    nested = TransformedEnv(inner, Compose(Compose(ObservationNoise(0.1, seed=2)), VisibilityGate(0.5)))
    policy = lambda td: td.set(ACT, torch.zeros(4, 4, 4))  # noqa: E731
    a, b = (env.rollout(6, policy=policy, break_when_any_done=False) for env in (flat, nested))
    assert torch.equal(a[("next", *OBS)], b[("next", *OBS)]) and a[OBS].shape[-1] == 50
    # a foreign transform that resizes the observation before a pursuit one: one clear error
    with pytest.raises(TransformConfigError) as excinfo:
        make_env(CatFrames(N=2, dim=-1, in_keys=[OBS]), ObservationNoise(0.1)).reset()
    assert "166-D" in one_line_error(excinfo)


@pytest.mark.parametrize("order", [(0, 1, 2, 3), (3, 2, 1, 0), (1, 3, 0, 2)])
def test_chain_passes_check_env_specs_and_runs_under_collector(order):
    env = make_env(*(ALL[i]() for i in order), **FAKE)
    check_env_specs(env, seed=0)
    collector = Collector(env, None, frames_per_batch=4 * 12, total_frames=4 * 24)
    batches = list(collector)
    collector.shutdown()
    assert len(batches) == 2
    data = batches[0]
    assert data[OBS].shape == (4, 12, 4, 50) and data["state"].shape == (4, 12, 338)
    # Delay 2 under the collector: applied = chosen two steps earlier in the same episode, else 0.
    chosen, applied, done = data[ACT], data[("next", *APPLIED)], data["next", "done"].reshape(4, 12)
    for e in range(4):
        episode_step = 0
        for t in range(12):
            expected = chosen[e, t - 2] if episode_step >= 2 else torch.zeros(4, 4)
            assert torch.equal(applied[e, t], expected), (e, t)
            episode_step = 0 if done[e, t] else episode_step + 1


# ---------------------------------------------------------------- the real env (once it exists)


def _real_env_or_skip():
    try:
        from pursuit.env import PursuitEnv

        return PursuitEnv(dict(map="tiny"), num_envs=2)
    except ImportError as error:  # the env module is written by another helper
        pytest.skip(f"PursuitEnv not available yet: {error}")


def test_real_env_chain_specs_and_collector():
    chain = [ActionDelay(1), ObservationNoise(0.05, seed=1), ObservationMask("lite"), VisibilityGate(0.45)]
    env = TransformedEnv(_real_env_or_skip(), Compose(*chain))
    check_env_specs(env, seed=0)
    assert env.observation_spec[OBS].shape == (2, 4, 50)
    collector = Collector(env, None, frames_per_batch=2 * 8, total_frames=2 * 8)
    data = next(iter(collector))
    collector.shutdown()
    assert data[OBS].shape == (2, 8, 4, 50) and data["state"].shape == (2, 8, 338)
    assert torch.all(data[ACT].abs() <= 1)


def test_real_env_gate_timeout_against_the_ungated_env():
    timeout = 3
    plain = TransformedEnv(_real_env_or_skip(), ObservationMask("lite"))
    gated = TransformedEnv(
        _real_env_or_skip(), Compose(VisibilityGate(1.0, timeout_steps=timeout), ObservationMask("lite"))
    )
    turn = torch.tensor([0.6, 0.2, 0.0, 0.5]).expand(2, 4, 4)  # deterministic: both envs see the same actions
    rollouts = []
    for env in (plain, gated):
        env.set_seed(0)
        rollouts.append(env.rollout(6, policy=lambda td: td.set(ACT, turn), break_when_any_done=False))
    plain_data, gated_data = rollouts
    target = torch.tensor([c in TARGET for c in LITE])
    count = torch.zeros(2, dtype=torch.long)  # episode steps at the root observation of each step
    for t in range(6):
        for obs_key, steps in ((OBS, count), (("next", *OBS), count + 1)):
            for e in range(2):
                ref, got = plain_data[obs_key][e, t], gated_data[obs_key][e, t]
                assert torch.equal(got[:, ~target], ref[:, ~target])
                expected = ref[:, target] if steps[e] >= timeout else torch.zeros_like(ref[:, target])
                assert torch.equal(got[:, target], expected), (t, e, obs_key)
        count = torch.where(plain_data["next", "done"][:, t, 0], 0, count + 1)


def test_runs_are_the_maximal_ranges_of_the_positions():
    from pursuit.transforms._channels import runs

    assert runs([0, 1, 2, 7, 8]) == ((0, 3), (7, 9))
    assert runs([5, 3, 4]) == ((3, 6),) and runs([]) == () and runs([2, 4]) == ((2, 3), (4, 5))


@given(st.sets(st.sampled_from(sorted(SPEC_BLOCKS)), min_size=1))
def test_the_mask_keeps_exactly_its_blocks_channels_by_slices_or_by_index(blocks):
    """Against the hand-copied layout: the kept channels in layout order, whether the transform
    copies them as a few slices (<= MAX_SLICE_RUNS ranges) or by index."""
    mask = ObservationMask(sorted(blocks))
    x = torch.randn(5, 4, 83)
    kept = sorted(c for b in blocks for c in range(*SPEC_BLOCKS[b]))
    assert torch.equal(mask._apply_transform(x), x[..., kept])
