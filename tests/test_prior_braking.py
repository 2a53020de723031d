"""The prior's braking on its own LiDAR (pursuit.baselines.guidance.braked, model.prior_brake):
its time constant against the delayed loop's roots, its commands against hand-computed ones, and
its promise in flight: under an action delay of up to prior_brake_delay steps a pursuer flying at
a return never comes within the shield distance of it."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from omegaconf import OmegaConf
from test_train_models import N_AGENTS, OBS_DIM, action_spec, model_cfg
from torchrl.envs.utils import ExplorationType, set_exploration_type

from pursuit.baselines.guidance import brake_time, braked, make_guidance_policy, make_prior, ray_cover_cos
from pursuit.config import ModelConfig
from pursuit.env.config import EnvConfig
from pursuit.env.layout import PROFILES, masked_slice
from pursuit.training.models import make_actor
from pursuit.world.sensing_lidar import UNIT_RAYS

ENV = OmegaConf.structured(EnvConfig)  # bounds (8, 4, 3) m/s, LiDAR 30 m, shield 2.2 m, dt 0.1 s
BLOCKS = PROFILES["lite"]
LIDAR, GUIDANCE = masked_slice(BLOCKS, "lidar"), masked_slice(BLOCKS, "guidance")
AHEAD = UNIT_RAYS.tolist().index([1.0, 0.0, 0.0])
LEFT = UNIT_RAYS.tolist().index([0.0, 1.0, 0.0])
BRAKE = ENV.shield_distance / ray_cover_cos()  # 2.48 m: the reading the braking stops at


def prior(delay: int = 3, brake: bool = True):
    return make_prior(ENV, {"prior_yaw_gain": 0.0, "prior_brake": brake, "prior_brake_delay": delay}, BLOCKS)


def observation(guidance, ranges: dict[int, float] | None = None) -> torch.Tensor:
    """One 50-D observation: the guidance direction, every LiDAR ray open (30 m) but `ranges` (m)."""
    obs = torch.zeros(OBS_DIM)
    obs[LIDAR] = 1.0
    for ray, metres in (ranges or {}).items():
        obs[LIDAR.start + ray] = metres / ENV.lidar_range
    obs[GUIDANCE] = torch.nn.functional.normalize(torch.tensor(guidance, dtype=torch.float32), dim=0)
    return obs


def loop_roots(gain: float, delay: int) -> np.ndarray:
    """Roots of g(t+1) = g(t) - gain g(t-delay): z^(D+1) - z^D + gain = 0."""
    coefficients = np.zeros(delay + 2)
    coefficients[0], coefficients[1] = 1.0, -1.0
    coefficients[-1] += gain
    return np.roots(coefficients)


def positive_roots(gain: float, delay: int) -> np.ndarray:
    roots = loop_roots(gain, delay)
    return roots[(np.abs(roots.imag) < 1e-6) & (roots.real > 0)].real


@pytest.mark.parametrize("delay", [1, 2, 3, 5])
def test_the_time_constant_is_the_largest_gain_without_oscillation(delay):
    """A delayed linear loop has no oscillating solution exactly when its characteristic equation
    has a positive real root (Gyori and Ladas): at dt / brake_time there is one (double, at
    D / (D + 1)); at 2 % more gain there is none. Checked on numpy's roots, not on the closed form."""
    gain = ENV.dt / brake_time(ENV.dt, delay)
    assert positive_roots(gain, delay).size and np.allclose(positive_roots(gain, delay), delay / (delay + 1),
                                                            atol=1e-3)
    assert positive_roots(1.02 * gain, delay).size == 0
    assert brake_time(0.1, 3) == pytest.approx(0.1 * 256 / 27) and brake_time(0.1, 0) == 0.1


def test_in_open_space_the_command_is_the_bare_prior():
    torch.manual_seed(0)
    obs = torch.zeros(256, OBS_DIM)
    obs[:, LIDAR] = 1.0
    obs[:, GUIDANCE] = torch.nn.functional.normalize(torch.randn(256, 3), dim=-1)
    torch.testing.assert_close(prior().command(obs), prior(brake=False).command(obs), atol=1e-6, rtol=0)


def test_the_rays_cover_every_direction_within_the_stated_angle():
    """Against 200,000 random directions: the nearest ray is never further than the covering
    radius, and some direction comes within 0.1 degree of it (it is the largest such angle)."""
    torch.manual_seed(0)
    directions = torch.nn.functional.normalize(torch.randn(200_000, 3, dtype=torch.float64), dim=-1)
    nearest = (directions @ UNIT_RAYS.T).amax(-1)
    assert nearest.min() >= ray_cover_cos() - 1e-9
    assert np.degrees(np.arccos(nearest.min().item())) > np.degrees(np.arccos(ray_cover_cos())) - 0.1
    assert BRAKE == pytest.approx(2.2 / 0.88649, abs=1e-3)


@pytest.mark.parametrize("metres", [2.0, 2.2, 2.6, 4.0, 6.0, 9.0, 20.0])
def test_a_return_dead_ahead_limits_the_speed_to_the_gap_over_the_time(metres):
    """Flying +x at 8 m/s toward a return at r m: the speed is min(8, (r - 2.48) / 0.948) m/s."""
    command = prior().command(observation([1.0, 0.0, 0.0], {AHEAD: metres}))
    speed = min(8.0, max(metres - BRAKE, 0.0) / brake_time(ENV.dt, 3))
    torch.testing.assert_close(command, torch.tensor([speed / 8.0, 0.0, 0.0, 0.0]), atol=1e-5, rtol=0)


def test_a_drift_toward_the_nearest_return_is_cut_and_the_rest_kept():
    """Guidance (0.6, 0.8, 0): 8 m/s along it scaled to the 4 m/s v_y bound is (3, 4, 0) m/s. A wall
    5 m to the left (+y), the nearest return: the straight line passes it 3 m off, wider than the
    braking distance, so the speed is not limited; the drift toward it is cut to
    (5 - 2.48) / 0.948 m/s."""
    command = prior().command(observation([0.6, 0.8, 0.0], {LEFT: 5.0}))
    drift = (5.0 - BRAKE) / brake_time(ENV.dt, 3)
    torch.testing.assert_close(command, torch.tensor([3.0 / 8.0, drift / 4.0, 0.0, 0.0]), atol=1e-5, rtol=0)


def fly_at_a_wall(delay: int, gap: float, lateral: float, normal=(1.0, 0.0, 0.0), brake_delay: int = 3,
                  brake_distance: float | None = None, steps: int = 150) -> float:
    """A pursuer at the origin, a plane wall `gap` m away with unit `normal` (each ray reads its
    distance along the ray to the plane, as the LiDAR would), the guidance straight at it along
    the normal tilted by `lateral` sideways; each command acts `delay` steps late (zeros before).
    Returns the closest perpendicular distance it came (m)."""
    p = prior(brake_delay)
    if brake_distance is not None:
        p.brake_distance = brake_distance
    n = torch.nn.functional.normalize(torch.tensor(normal, dtype=torch.float32), dim=0)
    side = torch.nn.functional.normalize(torch.linalg.cross(n, torch.tensor([0.0, 0.0, 1.0])), dim=0)
    direction = (n + lateral * side).tolist()
    pending = [torch.zeros(3)] * delay
    pos, closest = torch.zeros(3), gap
    for _ in range(steps):
        distance = gap - float(pos @ n)
        facing = UNIT_RAYS.float() @ n
        ranges = {ray: distance / float(c) for ray, c in enumerate(facing)
                  if c > 1e-6 and distance / float(c) < ENV.lidar_range}
        pending.append(p.command(observation(direction, ranges))[:3] * p.bound)
        pos = pos + ENV.dt * pending.pop(0)
        closest = min(closest, gap - float(pos @ n))
    return closest


WORST = (0.8865, 0.3672, 0.2817)  # a wall normal at the LiDAR's covering radius from every ray


@settings(max_examples=30, deadline=None)
@given(delay=st.integers(0, 3), gap=st.floats(3.0, 25.0), lateral=st.floats(0.0, 0.5),
       yaw=st.floats(0.0, 2 * np.pi), vertical=st.booleans())
def test_under_its_delay_the_prior_never_flies_into_a_wall_of_the_map(delay, gap, lateral, yaw, vertical):
    """The map's walls are voxel faces: in the body frame of an upright pursuer their normals are
    vertical (a ray) or horizontal at any yaw (within 22.5 degrees of a ray)."""
    normal = (0.0, 0.0, 1.0) if vertical else (float(np.cos(yaw)), float(np.sin(yaw)), 0.0)
    assert fly_at_a_wall(delay, gap, lateral, normal) >= ENV.shield_distance - 1e-4


@pytest.mark.parametrize("delay", [0, 1, 2])
def test_a_wall_at_the_rays_covering_radius_stays_out_of_the_shield(delay):
    """The worst direction between rays (27.6 degrees from the nearest three) up to two steps of
    delay; at three the flight at it overshoots to 1.92 m (docs/planner.md, "Braking")."""
    assert min(fly_at_a_wall(delay, gap, lateral, WORST) for gap in (3.0, 8.0, 20.0)
               for lateral in (0.0, 0.5)) >= ENV.shield_distance - 1e-4


def test_braking_sized_for_no_delay_or_on_the_bare_shield_flies_into_it():
    """The test above can fail: with the time constant of a zero delay (one step) the three-step
    flight overshoots past the shield distance, and braking on readings to 2.2 m lets a wall
    between rays come to 2.2 x 0.8865 m."""
    assert fly_at_a_wall(3, 20.0, 0.0, brake_delay=0) < ENV.shield_distance - 0.5
    assert fly_at_a_wall(0, 20.0, 0.0, WORST, brake_distance=ENV.shield_distance) < ENV.shield_distance - 0.2


def test_an_untrained_residual_actor_is_guidance_with_its_braking():
    """The default prior brakes; an untrained residual actor's greedy action is that GUIDANCE's
    exactly, on random observations whose LiDAR reads near and far returns."""
    torch.manual_seed(1)
    defaults = OmegaConf.structured(ModelConfig)
    assert defaults.prior_brake and defaults.prior_brake_delay == 3
    actor = make_actor(model_cfg(), OBS_DIM, N_AGENTS, action_spec(), prior=make_prior(ENV, defaults, BLOCKS))
    from test_train_models import obs_td

    td = obs_td(64)
    td["agents", "observation"][..., LIDAR] = torch.rand(64, N_AGENTS, 26) * 0.3
    td["agents", "observation"][..., GUIDANCE] = torch.nn.functional.normalize(
        torch.randn(64, N_AGENTS, 3), dim=-1)
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        residual = actor(td.clone())["agents", "action"]
    follower = make_guidance_policy(ENV, BLOCKS, defaults)(td.clone())["agents", "action"]
    bare = make_guidance_policy(ENV, BLOCKS)(td.clone())["agents", "action"]
    torch.testing.assert_close(follower, residual, atol=0, rtol=0)
    assert (follower - bare).abs().amax() > 0.1  # the braking acted on these observations


def test_checkpoints_before_the_braking_load_without_it_and_eval_can_turn_it_off():
    from pathlib import Path

    from test_evaluate import compose_eval

    from pursuit.evaluation.config import EvalConfigError
    from pursuit.evaluation.eval import _source
    from pursuit.training.builders import config_from_yaml

    stored = Path(__file__).parents[1] / "tests/data/config_2026-12-22_before_braking.yaml"
    assert config_from_yaml(stored.read_text()).model.prior_brake is False
    source = _source(compose_eval("suite=main", "baseline=guidance", "baseline.prior_brake=false"))
    assert source.config.model.prior_brake is False and source.meta["prior_brake"] is False
    assert _source(compose_eval("suite=main", "baseline=guidance")).config.model.prior_brake is True
    with pytest.raises(EvalConfigError, match="baseline=guidance"):
        _source(compose_eval("suite=main", "baseline=apf_pn", "baseline.prior_brake=false"))


def test_a_braking_prior_without_lidar_or_with_an_impossible_delay_is_refused():
    from test_config import make

    from pursuit.config.checks import ConfigError, validate

    no_lidar = "baseline.blocks=[guidance,self_v,target_dp]"
    with pytest.raises(ConfigError, match="prior_brake=true brakes on the actor's LiDAR"):
        validate(make("baseline=ours_lite", "model.guidance_prior=true", no_lidar))
    validate(make("baseline=ours_lite", "model.guidance_prior=true", no_lidar, "model.prior_brake=false"))
    with pytest.raises(ConfigError, match="prior_brake_delay=-1"):
        validate(make("baseline=ours_lite", "model.prior_brake_delay=-1"))


def test_a_braked_residual_cannot_fly_into_what_the_prior_brakes_for():
    """model.brake_residual: a residual that pushes full speed at a wall 4 m ahead is braked with
    the command (the mean's speed is the braking limit); added after the braking it is not. At a
    zero residual both are GUIDANCE."""
    from pursuit.training.models import ResidualCommand

    obs = observation([1.0, 0.0, 0.0], {AHEAD: 4.0}).expand(2, OBS_DIM)
    limit = (4.0 - BRAKE) / brake_time(ENV.dt, 3) / 8.0
    push = torch.tensor([[0.0, 0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]]).atanh().clamp(max=10.0)
    braked_loc, _ = ResidualCommand(prior(), 1.0, 0.02, brake_residual=True)(obs, push)
    added_loc, _ = ResidualCommand(prior(), 1.0, 0.02)(obs, push)
    torch.testing.assert_close(braked_loc[:, 0], torch.tensor([limit, limit]), atol=1e-5, rtol=0)
    torch.testing.assert_close(added_loc[0], braked_loc[0], atol=0, rtol=0)
    assert added_loc[1, 0] > limit + 0.9


def test_the_braking_gradient_is_finite_where_a_ray_has_exactly_no_room():
    """A ray whose return sits exactly at the braking distance from the flight line (room 0 in
    `braked`) met sqrt's infinite slope at 0 and gave the actor a NaN gradient; one such sample
    turned a training run into NaN (2026-12-22). The gradient is finite there now."""
    rays, d = UNIT_RAYS.float(), 2.48
    g = torch.Generator().manual_seed(0)
    hits = 0
    for _ in range(200):
        v = torch.randn(1, 3, generator=g) * 5
        cos = (v / v.norm()) @ rays.T
        k = int(torch.argmax(((cos > 0.2) & (cos < 0.95)).float()))
        r = torch.full((1, 26), 30.0)
        r0 = (d * d / (1 - cos[0, k] ** 2)).sqrt()
        for step in range(-64, 65):  # the floats next to the exact distance, one ulp apart
            r[0, k] = r0 + step * torch.finfo(torch.float32).eps * r0
            room = d * d - (1.0 - cos * cos).clamp_min(0.0) * r * r
            if float(room[0, k]) == 0.0:
                leaf = v.clone().requires_grad_()
                braked(leaf, r, rays, d, 0.95).sum().backward()
                assert torch.isfinite(leaf.grad).all(), leaf.grad
                hits += 1
                break
        if hits >= 3:
            break
    assert hits >= 3, "no exact-zero room constructed; the test checks nothing"
