"""Checkpoints: atomic writes, weights-only loads, resume resolution, RNG capture; the curriculum."""

import os
import random
from pathlib import Path

import numpy as np
import pytest
import torch

from pursuit import checkpoint as ck
from pursuit.curriculum import Curriculum


def payload(value: float, baseline="ours_lite", seed=0):
    return {"weights": torch.full((3,), value), "baseline": baseline, "seed": seed, "compat": {"obs_dim": 50}}


def test_round_trip_and_pruning(tmp_path):
    for it in range(1, 6):
        ck.save_checkpoint(payload(it), tmp_path, it, keep=2)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["iter_0000004.pt", "iter_0000005.pt", "last.pt"]
    loaded = ck.load_checkpoint(tmp_path / "last.pt")
    assert torch.equal(loaded["weights"], torch.full((3,), 5.0)) and loaded["format"] == ck.FORMAT_VERSION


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
    with pytest.raises(ck.CheckpointError, match="unreadable"):
        ck.load_checkpoint(path)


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


def test_promotion_needs_a_full_window_of_recent_success():
    cur = Curriculum(1, 3, promote_success=0.75, window=4, stage_frames=0)
    assert not cur.record(torch.tensor([True, True, True]), 10)  # window not full yet
    assert cur.record(torch.tensor([False]), 10)  # 3/4 = 0.75 over a full window
    assert cur.stage == 2 and cur.frames_in_stage == 0 and len(cur.recent) == 0
    assert not cur.record(torch.tensor([True, False, False, True, False, True]), 10)  # last 4: 2/4
    assert cur.stage == 2 and cur.success_rate == 0.5


def test_promotion_on_frame_budget_and_never_past_final():
    cur = Curriculum(2, 3, promote_success=0.9, window=100, stage_frames=1000)
    assert not cur.record(torch.zeros(0, dtype=torch.bool), 999)
    assert cur.record(torch.zeros(0, dtype=torch.bool), 1)
    assert cur.stage == 3 and cur.promotions == [(1000, 3)]
    assert not cur.record(torch.ones(500, dtype=torch.bool), 10_000)
    assert cur.stage == 3


def test_curriculum_state_round_trip():
    cur = Curriculum(1, 5, window=3, stage_frames=50)
    cur.record(torch.tensor([True, False]), 60)
    cur.record(torch.tensor([True]), 5)
    restored = Curriculum(1, 5, window=3, stage_frames=50)
    restored.load_state_dict(cur.state_dict())
    assert restored.state_dict() == cur.state_dict() and restored.stage == 2


def _ended(done_rows, length_rows, success_rows):
    """A batch [E, T] holding the env's root entries uncut_episodes reads."""
    from tensordict import TensorDict

    done = torch.tensor(done_rows, dtype=torch.bool).unsqueeze(-1)
    return TensorDict({"next": {"done": done, "info": {
        "episode_steps": torch.tensor(length_rows).unsqueeze(-1),
        "success": torch.tensor(success_rows, dtype=torch.bool).unsqueeze(-1)}}}, batch_size=done.shape[:2])


def test_uncut_episodes_counts_only_episodes_no_reset_could_cut():
    from pursuit.curriculum import uncut_episodes

    # 4-step batch, 10 steps since the last reset before it, resets 20 steps apart, max 8 steps:
    # an episode counts if it started at step <= 12 (12 + 8 <= 20). Row 0 ends at step 11 after 11
    # steps (start 0: counts); row 1 ends at step 13 after 1 step (start 12: counts) and at step 14
    # after 1 step (start 13: cut-prone, not counted); row 2 ends at step 12 after 2 steps (start
    # 10: counts); row 3 never ends.
    data = _ended([[1, 0, 0, 0], [0, 0, 1, 1], [0, 1, 0, 0], [0, 0, 0, 0]],
                  [[11, 0, 0, 0], [0, 0, 1, 1], [0, 2, 0, 0], [0, 0, 0, 0]],
                  [[1, 0, 0, 0], [0, 0, 0, 1], [0, 1, 0, 0], [0, 0, 0, 0]])
    mask = uncut_episodes(data, steps_before=10, steps_between_resets=20, max_steps=8)
    assert mask.tolist() == [[True, False, False, False], [False, False, True, False],
                             [False, True, False, False], [False] * 4]
    # Without periodic resets every ended episode counts; with resets closer than max_steps, too.
    done = data["next", "done"].squeeze(-1)
    assert torch.equal(uncut_episodes(data, 10, float("inf"), 8), done)
    assert torch.equal(uncut_episodes(data, 10, 6, 8), done)


def test_a_periods_outcomes_enter_the_window_in_sub_env_order():
    from pursuit.curriculum import in_sub_env_order

    # batch 1: env 2 ended (success), env 0 ended (fail); batch 2: env 0 (success), env 1 (fail)
    outcomes = [(torch.tensor([False, True]), torch.tensor([0, 2])),
                (torch.tensor([True, False]), torch.tensor([0, 1]))]
    assert in_sub_env_order(outcomes).tolist() == [False, True, False, True]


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
    assert "\n" not in str(info.value)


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
