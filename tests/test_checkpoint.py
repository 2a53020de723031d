"""Checkpoints: atomic writes, weights-only loads, resume resolution, RNG capture; the curriculum."""

import os
import random
from pathlib import Path

import numpy as np
import pytest
import torch

from pursuit.training import checkpoint as ck
from pursuit.training.curriculum import Curriculum


def payload(value: float, baseline="ours_lite", seed=0):
    return {"weights": torch.full((3,), value), "baseline": baseline, "seed": seed, "compat": {"obs_dim": 50}}


def test_round_trip_and_pruning(tmp_path):
    for it in range(1, 6):
        ck.save_checkpoint(payload(it), tmp_path, it, keep=2)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["iter_0000004.pt", "iter_0000005.pt", "last.pt"]
    loaded = ck.load_checkpoint(tmp_path / "last.pt")
    assert torch.equal(loaded["weights"], torch.full((3,), 5.0)) and loaded["format"] == ck.FORMAT_VERSION


def test_pruning_leaves_a_reused_dirs_later_files_and_keeps_the_new_one(tmp_path):
    """A run dir reused after a longer run: its iter_0000700.pt must not get the new run's
    iter_0000100.pt deleted as the oldest file."""
    ck.save_checkpoint(payload(7), tmp_path, 700, keep=1)
    for it in (100, 200):
        ck.save_checkpoint(payload(it), tmp_path, it, keep=1)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["iter_0000200.pt", "iter_0000700.pt", "last.pt"]


def test_crash_during_write_keeps_previous_checkpoint(tmp_path, monkeypatch):
    ck.save_checkpoint(payload(1.0), tmp_path, 1, periodic=False)
    real_save = torch.save

    def crash_midway(obj, f, *args, **kwargs):
        real_save(obj, f, *args, **kwargs)
        f.truncate(10)  # leave a truncated file behind, then die
        raise KeyboardInterrupt("killed during the write")

    monkeypatch.setattr(torch, "save", crash_midway)
    with pytest.raises(KeyboardInterrupt):
        ck.save_checkpoint(payload(2.0), tmp_path, 2, periodic=False)
    monkeypatch.setattr(torch, "save", real_save)
    assert [p.name for p in tmp_path.iterdir()] == ["last.pt"]  # no temp file left either
    assert torch.equal(ck.load_checkpoint(tmp_path / "last.pt")["weights"], torch.full((3,), 1.0))


def test_bad_files_give_one_line(tmp_path):
    with pytest.raises(ck.CheckpointError, match="does not exist") as info:
        ck.load_checkpoint(tmp_path / "nope.pt")
    assert "\n" not in str(info.value)
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"not a checkpoint at all")
    with pytest.raises(ck.CheckpointError, match="unreadable"):
        ck.load_checkpoint(garbage)


class Evil:
    def __reduce__(self):
        return (os.system, ("echo pwned",))


def test_weights_only_refuses_pickled_code(tmp_path):
    path = tmp_path / "evil.pt"
    torch.save({"format": ck.FORMAT_VERSION, "x": Evil()}, path)
    with pytest.raises(ck.CheckpointError, match="unreadable") as info:
        ck.load_checkpoint(path)
    # In this project's words: not torch's text, with its colour codes and its advice to load with
    # weights_only=False (which would run the code).
    text = str(info.value)
    assert "\x1b" not in text and "weights_only=False" not in text and "\n" not in text
    assert "Python objects other than tensors" in text


def test_compatibility_mismatch_names_the_setting():
    saved = {"compat": {"obs_dim": 83, "n_agents": 4}, "baseline": "full_obs"}
    ck.check_compatible(saved, {"obs_dim": 83, "n_agents": 4})
    expected = r"obs_dim is 83 there but 50 here.*baseline=full_obs"
    with pytest.raises(ck.CheckpointError, match=expected) as info:
        ck.check_compatible(saved, {"obs_dim": 50, "n_agents": 4}, "x.pt")
    assert "\n" not in str(info.value)


def test_resolve_resume(tmp_path):
    run_root = tmp_path / "outputs" / "ours_lite_s0"
    old, new, other, current = (run_root / n for n in ("t1", "t2", "t3", "t4"))
    ck.save_checkpoint(payload(1.0), old / "checkpoints", 1)
    ck.save_checkpoint(payload(2.0), new / "checkpoints", 1)
    ck.save_checkpoint(payload(3.0, baseline="full_obs"), other / "checkpoints", 1)
    os.utime(old / "checkpoints" / "last.pt", (1, 1))  # older
    os.utime(other / "checkpoints" / "last.pt")  # newest, but another baseline
    assert ck.resolve_resume("auto", current, "ours_lite", 0) == new / "checkpoints" / "last.pt"
    assert ck.resolve_resume("auto", current, "ours_lite", 1) is None  # another seed: fresh start
    assert ck.resolve_resume(None, current, "ours_lite", 0) is None
    assert ck.resolve_resume(str(old), current, "ours_lite", 0) == old / "checkpoints" / "last.pt"
    file = old / "checkpoints" / "iter_0000001.pt"
    assert ck.resolve_resume(str(file), current, "ours_lite", 0) == file
    with pytest.raises(ck.CheckpointError, match="does not exist"):
        ck.resolve_resume(str(tmp_path / "missing.pt"), current, "ours_lite", 0)
    with pytest.raises(ck.CheckpointError, match="holds no"):
        ck.resolve_resume(str(tmp_path), current, "ours_lite", 0)


def test_rng_state_round_trip_through_a_weights_only_file(tmp_path):
    gen = torch.Generator().manual_seed(7)
    torch.manual_seed(1), np.random.seed(1), random.seed(1)
    ck.save_checkpoint({"rng": ck.rng_state({"env._rng": gen})}, tmp_path, 1, periodic=False)
    first = (torch.rand(3), np.random.rand(3), random.random(), torch.rand(3, generator=gen))
    ck.restore_rng_state(ck.load_checkpoint(tmp_path / "last.pt")["rng"], {"env._rng": gen})
    again = (torch.rand(3), np.random.rand(3), random.random(), torch.rand(3, generator=gen))
    assert torch.equal(first[0], again[0]) and np.array_equal(first[1], again[1])
    assert first[2] == again[2] and torch.equal(first[3], again[3])


# ----- curriculum -------------------------------------------------------------------------


def test_gate_tau_per_stage_is_spec_table():
    cur = Curriculum(1, 5)
    taus = {}
    for stage in range(1, 6):
        cur.stage = stage
        taus[stage] = cur.gate_tau
    assert taus == {1: None, 2: None, 3: 0.45, 4: 0.60, 5: 0.70}


def _batch(ends, steps=8, envs=None):
    """A batch [E, T] of the entries Curriculum.record reads. ``ends``: per sub-env, a list of
    (step in the batch 1..T, episode length, success) for the episodes that ended in it."""
    from tensordict import TensorDict

    envs = envs or len(ends)
    done = torch.zeros(envs, steps, dtype=torch.bool)
    length = torch.zeros(envs, steps, dtype=torch.int64)
    success = torch.zeros(envs, steps, dtype=torch.bool)
    for e, rows in enumerate(ends):
        for t, n, s in rows:
            done[e, t - 1], length[e, t - 1], success[e, t - 1] = True, n, bool(s)
    return TensorDict({"next": {"done": done.unsqueeze(-1), "info": {
        "episode_steps": length.unsqueeze(-1), "success": success.unsqueeze(-1)}}}, batch_size=[envs, steps])


def test_promotion_needs_a_full_window_of_recent_success():
    cur = Curriculum(1, 3, promote_success=0.75, window=4, stage_frames=0)
    assert not cur.record(_batch([[(2, 2, 1), (5, 3, 1)], [(4, 4, 1)]]), 0)  # 3 in the window: not full
    assert cur.record(_batch([[(1, 4, 0)], []]), 8)  # 3/4 = 0.75 over a full window
    assert cur.stage == 2 and cur.frames_in_stage == 0 and len(cur.recent) == 0
    assert cur.stage_start_step == 16 and cur.promotion_reasons == ["success"]
    # episodes begun in stage 2 (from step 16 on): the last 4 of 1, 0, 0, 1, 0, 1 are 2/4
    assert not cur.record(_batch([[(2, 2, 1), (4, 2, 0), (6, 2, 0)], [(3, 3, 1), (5, 2, 0), (8, 3, 1)]]), 16)
    assert cur.stage == 2 and cur.success_rate == 0.5


def test_the_window_counts_only_episodes_begun_in_the_stage():
    cur = Curriculum(1, 3, promote_success=0.5, window=2, stage_frames=32)  # 2 batches
    assert cur.record(_batch([[], []]), 0) is False and cur.record(_batch([[], []]), 8)  # frame budget
    assert cur.stage_start_step == 16 and cur.promotion_reasons == ["frame budget"]
    # ending at steps 17 and 20: lengths 5 (begun at 12, in stage 1) and 4 (begun at 16, in stage 2)
    cur.record(_batch([[(1, 5, 1)], [(4, 4, 0)]]), 16)
    assert list(cur.recent) == [False]


def test_a_success_promotion_waits_for_the_burn_in():
    """The first episodes to end in a stage are its short ones; until the stage is burn_in steps
    old a full window of successes does not promote."""
    cur = Curriculum(1, 3, promote_success=0.5, window=2, burn_in=20)
    assert not cur.record(_batch([[(3, 3, 1)], [(5, 5, 1)]]), 0)  # full window, stage 8 steps old
    assert not cur.record(_batch([[], []]), 8)  # 16 steps
    assert cur.record(_batch([[], []]), 16)  # 24 >= 20: promoted on the window it holds
    assert cur.promotion_reasons == ["success"]


def test_promotion_on_frame_budget_and_never_past_final():
    cur = Curriculum(2, 3, promote_success=0.9, window=100, stage_frames=1000)
    assert not cur.record(_batch([[]], steps=999), 0)
    assert cur.record(_batch([[]], steps=1), 999)
    assert cur.stage == 3 and cur.promotions == [(1000, 3)]
    assert not cur.record(_batch([[(t, t, 1) for t in range(1, 501)]], steps=500), 1000)
    assert cur.stage == 3


def test_curriculum_state_round_trip():
    cur = Curriculum(1, 5, window=3, stage_frames=50)
    cur.record(_batch([[(2, 2, 1)], [(1, 1, 0)]], steps=30), 0)
    cur.record(_batch([[(1, 31, 1)]], steps=5), 30)
    restored = Curriculum(1, 5, window=3, stage_frames=50)
    restored.load_state_dict(cur.state_dict())
    assert restored.state_dict() == cur.state_dict() and restored.stage == 2


def _flip_inside_a_tensor(path: Path) -> None:
    """Invert 256 bytes of the largest stored tensor's data inside the zip (its CRC then breaks,
    which torch.load does not check)."""
    import zipfile

    with zipfile.ZipFile(path) as z:
        info = max((i for i in z.infolist() if "/data/" in i.filename), key=lambda i: i.file_size)
    raw = bytearray(path.read_bytes())
    start = info.header_offset + 30 + len(info.filename.encode()) + len(info.extra)
    for i in range(start, start + min(256, info.file_size)):
        raw[i] ^= 0xFF
    path.write_bytes(bytes(raw))


def test_a_flipped_byte_inside_a_tensor_is_refused_in_one_line(tmp_path):
    big = {"weights": torch.randn(4096), "config": "x: 1", "iteration": 3}
    last = ck.save_checkpoint(big, tmp_path, 3, periodic=False)
    assert torch.equal(ck.load_checkpoint(last)["weights"], big["weights"])
    _flip_inside_a_tensor(last)
    with pytest.raises(ck.CheckpointError, match="corrupted") as info:
        ck.load_checkpoint(last)
    assert "\n" not in str(info.value) and str(last) in str(info.value)


@pytest.mark.parametrize("damage", ["truncated", "text"])
def test_truncated_and_text_files_are_refused_in_one_line(tmp_path, damage):
    last = ck.save_checkpoint(payload(1.0), tmp_path, 1, periodic=False)
    if damage == "truncated":
        last.write_bytes(last.read_bytes()[: len(last.read_bytes()) // 2])
    else:
        last.write_text("epoch,loss\n1,0.5\n")
    with pytest.raises(ck.CheckpointError, match="unreadable") as info:
        ck.load_checkpoint(last)
    assert "\n" not in str(info.value) and "\x1b" not in str(info.value)


def test_orphan_temp_files_of_dead_writers_are_cleaned_and_live_ones_kept(tmp_path):
    import os
    import subprocess

    dead = subprocess.Popen(["true"])
    dead.wait()
    orphan = tmp_path / f".last.pt.{dead.pid}.abc.tmp"
    live = tmp_path / f".last.pt.{os.getpid()}.xyz.tmp"
    orphan.write_bytes(b"half")
    live.write_bytes(b"busy")
    ck.save_checkpoint(payload(1.0), tmp_path, 1, periodic=False)
    assert not orphan.exists() and live.exists()


# ----- running episodes ---------------------------------------------------------------------


def test_running_episodes_restore_the_game_the_transforms_and_the_carrier(tmp_path):
    """Saved after a batch and restored into a freshly built env and collector (which reset their
    episodes), every piece equals the original's: the game state, the gate's step counters and
    the carrier (a GRU's hidden state included)."""
    from hydra import compose, initialize_config_dir
    from torchrl.collectors import Collector

    from pursuit.config import CONF_DIR
    from pursuit.training.builders import make_env, make_policy

    with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
        overrides = ["+experiment=tiny", "model=gru", "model.gru_hidden=8", "env.stage=3"]  # stage 3: gated
        cfg = compose("config", overrides=overrides)

    def build(seed):
        env = make_env(cfg, 4)
        env.set_seed(seed)
        policy = make_policy(cfg, env)
        return env, Collector(env, policy, frames_per_batch=4 * 12, total_frames=-1,
                              auto_register_policy_transforms=False)

    env, collector = build(0)
    next(iter(collector))
    last = ck.save_checkpoint({"episodes": ck.running_episodes(env, collector)}, tmp_path, 1, periodic=False)
    saved = ck.load_checkpoint(last)["episodes"]  # through a file: weights_only and the digest
    fresh_env, fresh_collector = build(1)
    gate = lambda e: next(t for t in e.transform if type(t).__name__ == "VisibilityGate")  # noqa: E731
    assert not torch.equal(gate(fresh_env).steps, gate(env).steps)  # the fresh one starts at 0
    assert ck.continue_episodes(saved, fresh_env, fresh_collector)
    assert torch.equal(gate(fresh_env).steps, gate(env).steps)
    a, b = env.base_env.episode_state(), fresh_env.base_env.episode_state()
    assert all(torch.equal(a["game"][k], b["game"][k]) for k in a["game"])
    assert torch.equal(a["last_obs"], b["last_obs"])
    assert (fresh_collector._carrier == collector._carrier).all()
    collector.shutdown()
    fresh_collector.shutdown()


def test_running_episodes_of_another_size_are_not_restored():
    saved = {"batch_size": [8], "carrier": [], "env": {}, "transforms": []}

    class Carrier:
        batch_size = torch.Size([4])

    class Holder:
        _carrier = Carrier()

    assert not ck.continue_episodes(saved, None, Holder()) and not ck.continue_episodes(None, None, Holder())

    class Env:  # one transform where the saved episodes had two: refused before any write
        transform = [object()]
        base_env = None

    other_stack = {"batch_size": [4], "carrier": [], "env": {}, "transforms": [{}, {}]}
    assert not ck.continue_episodes(other_stack, Env(), Holder())


def test_a_release_copy_drops_the_running_episodes_and_verifies(tmp_path):
    big = {"weights": torch.randn(8), "iteration": 4, "episodes": {"carrier": [[["x"], torch.zeros(1000)]]}}
    src = ck.save_checkpoint(big, tmp_path / "run", 4, periodic=False)
    copy = ck.load_checkpoint(ck.release_copy(src, tmp_path / "ship"))
    assert "episodes" not in copy and torch.equal(copy["weights"], big["weights"]) and copy["iteration"] == 4


def test_weights_of_a_compiled_multiagent_mlp_load_into_a_fresh_one():
    """train.compile: after a compiled forward torchrl's MultiAgentMLP lists meta tensors in its
    state_dict; the checkpoint's weights leave them out, so they hash and load into a fresh net."""
    from torchrl.modules import MultiAgentMLP

    def make():
        torch.manual_seed(0)
        return MultiAgentMLP(n_agent_inputs=5, n_agent_outputs=2, n_agents=4, centralized=False,
                             share_params=True, num_cells=[8])

    mlp, fresh = make(), make()
    with torch.no_grad():
        for p in mlp.parameters():
            p.add_(1.0)
    torch.compile(lambda x: mlp(x).sum(), backend="eager")(torch.randn(3, 4, 5)).backward()
    weights = ck.weights(mlp)
    assert set(weights) == set(fresh.state_dict())
    ck.payload_digest({"policy": weights})  # a meta tensor has no bytes to hash
    fresh.load_state_dict(weights)
    x = torch.randn(3, 4, 5)
    torch.testing.assert_close(fresh(x), mlp(x))
