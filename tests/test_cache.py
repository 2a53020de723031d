"""Per-map cache tables carry a checksum: a damaged value inside an intact file is found and rebuilt."""

from __future__ import annotations

import warnings

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from pursuit.env import PursuitEnv
from pursuit.world import cache
from pursuit.world.maps import load_map
from pursuit.world.planner import Planner
from pursuit.world.sensing import Sensing


@settings(max_examples=40, deadline=None)
@given(index=st.integers(0, 4 * 37 - 1), bit=st.integers(0, 7), which=st.sampled_from(["a", "b"]))
def test_checksum_changes_with_any_flipped_bit(index, bit, which):
    table = {"a": torch.arange(37, dtype=torch.int32), "b": [torch.ones(37, dtype=torch.float32), 3]}
    before = cache.content_checksum(table)
    target = table["a"] if which == "a" else table["b"][0]
    target.view(torch.uint8)[index] ^= 1 << bit
    assert cache.content_checksum(table) != before


def test_checksum_reads_structure_as_well_as_bytes():
    t = torch.arange(6, dtype=torch.int16)
    assert cache.content_checksum({"x": t}) != cache.content_checksum({"y": t})
    assert cache.content_checksum(t) != cache.content_checksum(t.reshape(2, 3))
    assert cache.content_checksum(t) != cache.content_checksum(t.view(torch.uint8))


def _damage_one_value(path):
    """Change one element of the largest tensor in a table file, keeping the stored checksum:
    what a flipped bit inside an intact file looks like to the loader."""
    wrapper = torch.load(path, weights_only=True)
    tensors = []

    def collect(value):
        if isinstance(value, torch.Tensor):
            tensors.append(value)
        elif isinstance(value, dict):
            for v in value.values():
                collect(v)
        elif isinstance(value, list | tuple):
            for v in value:
                collect(v)

    collect(wrapper["content"])
    big = max(tensors, key=lambda t: t.numel())
    big.view(-1).view(torch.uint8)[big.numel() // 2 * big.element_size()] ^= 0x10
    torch.save(wrapper, path)


def _tiny_env(tmp_path, planner=None):
    m = load_map("tiny")
    planner = planner or Planner(m, cache_dir=tmp_path)
    sensing = Sensing(m, cache_dir=tmp_path)
    env = PursuitEnv({"map": "tiny"}, num_envs=2, voxel_map=m, planner=planner, sensing=sensing)
    env.set_seed(0)
    return env, planner


@pytest.mark.parametrize("prefix", ["planner-", "sensing_", "env_coverage_", "env_starts_"])
def test_a_damaged_value_in_any_table_is_found_and_rebuilt(tmp_path, monkeypatch, prefix):
    monkeypatch.setenv("PURSUIT_CACHE_DIR", str(tmp_path))
    env, planner = _tiny_env(tmp_path)
    clean = env.reset()["agents", "observation"]
    points = torch.rand(200, 3) * planner.voxel_map.extent
    distance = planner.distance(points, points.flip(0))
    (path,) = [p for p in tmp_path.iterdir() if p.name.startswith(prefix)]
    _damage_one_value(path)
    cache._VERIFIED.clear()  # a new process
    with pytest.warns(RuntimeWarning, match="checksum") as record:
        env2, planner2 = _tiny_env(tmp_path)
    assert path.name in " ".join(str(w.message) for w in record)
    assert torch.equal(env2.reset()["agents", "observation"], clean)
    assert torch.equal(planner2.distance(points, points.flip(0)), distance)
    cache._VERIFIED.clear()
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the rewritten file is good
        _tiny_env(tmp_path)


def test_a_table_written_before_checksums_is_rebuilt_once(tmp_path):
    path = tmp_path / "t.pt"
    torch.save(torch.arange(5), path)  # the earlier format: the bare tensor
    with pytest.warns(RuntimeWarning, match="without a checksum"):
        assert cache.load_table(path, lambda t: None, "test") is None
    cache.save_table(torch.arange(5), path)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert torch.equal(cache.load_table(path, lambda t: None, "test"), torch.arange(5))


def test_the_checksum_is_checked_once_per_file_per_process(tmp_path, monkeypatch):
    path = tmp_path / "t.pt"
    cache.save_table({"x": torch.arange(5)}, path)
    cache._VERIFIED.clear()
    calls = []
    real = cache.content_checksum
    monkeypatch.setattr(cache, "content_checksum", lambda obj: calls.append(1) or real(obj))
    for _ in range(3):
        assert cache.load_table(path, lambda t: None, "test") is not None
    assert len(calls) == 1
