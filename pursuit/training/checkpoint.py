"""Training checkpoints: atomic save, ``weights_only`` load, and a compatibility check.

A checkpoint is a plain dict of tensors, state dicts and Python values, so it loads with
``torch.load(weights_only=True)`` (no pickled code runs on load). The config is stored as a yaml
string. Keys:

- ``format``: :data:`FORMAT_VERSION`; ``iteration``, ``frames``;
- ``config``: the resolved config as yaml; ``compat``: the shapes the weights need (see
  :func:`compatibility_signature`);
- ``policy``, ``critic``, ``loss``, ``optimizer``, ``scheduler``: state dicts;
- ``curriculum``: :meth:`pursuit.training.curriculum.Curriculum.state_dict`; ``rng``: :func:`rng_state`;
- ``logger``: the tracker's resumable state (may be absent);
- ``episodes``: the episodes in flight (:func:`running_episodes`), so a resume continues them and a
  checkpoint cuts none (format 3; earlier files resume with fresh episodes);
- ``digest``: SHA-256 over every value above (:func:`payload_digest`), written at save and checked
  at load, so a flipped byte inside a tensor is refused with one line instead of loading as a
  garbage policy (a zip's own CRC is not verified by ``torch.load``). Format 1 files, written
  before digests, load unverified.
"""

from __future__ import annotations

import hashlib
import sys
from pathlib import Path

import torch
from omegaconf import OmegaConf

from pursuit.env.rng import env_generators, restore_rng_state, rng_state  # noqa: F401 (re-exported)
from pursuit.errors import PursuitError
from pursuit.training.lr_schedules import restore_schedule
from pursuit.world.cache import atomic_torch_save, feed_content, torch_load_problem

FORMAT_VERSION = 3  # 2: with a digest; 3: with the running episodes
READABLE_FORMATS = (1, 2, 3)
LAST = "last.pt"


class CheckpointError(PursuitError):
    """A checkpoint that cannot be used here; the message names the file and the fix."""


def save_checkpoint(payload: dict, directory: str | Path, iteration: int, keep: int = 3,
                    periodic: bool = True) -> Path:
    """Write ``last.pt`` (and ``iter_<n>.pt`` when ``periodic``) atomically; keep the newest
    ``keep`` periodic files. Returns the path of ``last.pt``. ``last.pt`` is written first, so a
    kill between the two writes never leaves it older than the newest ``iter_<n>.pt``."""
    directory = Path(directory)
    payload = {k: v for k, v in payload.items() if k not in ("format", "digest")}
    payload = {"format": FORMAT_VERSION, **payload}
    payload["digest"] = payload_digest(payload)
    atomic_torch_save(payload, directory / LAST)
    if periodic and keep > 0:
        atomic_torch_save(payload, directory / f"iter_{iteration:07d}.pt")
        # Only files up to this iteration count: a dir that holds a longer, earlier run's files
        # (a reused hydra.run.dir) must not make this run delete the file it just wrote.
        ours = [p for p in sorted(directory.glob("iter_*.pt")) if _iteration_of(p) <= iteration]
        for old in ours[:-keep]:
            old.unlink()
    return directory / LAST


def weights(module: torch.nn.Module) -> dict:
    """``module.state_dict()`` without meta-device tensors.

    After a ``torch.compile``d forward (``train.compile``), torchrl's ``MultiAgentMLP`` leaves the
    meta-device tensors of its functional copy (``_empty_net``) registered as parameters, so they
    appear in ``state_dict()`` (torch 2.13, torchrl 0.14: compile ``lambda x: mlp(x).sum()`` with
    ``backend="eager"`` and call it once). They hold no data and a fresh module has no such keys, so
    a checkpoint leaves them out; the weights themselves are in ``params``.
    """
    return {k: v for k, v in module.state_dict().items() if not v.is_meta}


def _iteration_of(path: Path) -> float:
    try:
        return int(path.stem.removeprefix("iter_"))
    except ValueError:
        return float("inf")  # not a name save_checkpoint writes: never pruned by it


def payload_digest(payload: dict) -> str:
    """SHA-256 hex digest of a checkpoint's content: every key path, tensor (dtype, shape, bytes)
    and plain value, in sorted key order (`feed_content`); the ``digest`` entry itself is left out."""
    h = hashlib.sha256()
    feed_content(payload, h.update, skip_root=("digest",))
    return h.hexdigest()


def load_checkpoint(path: str | Path) -> dict:
    """Load a checkpoint with ``weights_only=True`` and verify its digest. A missing, truncated,
    corrupted or foreign file raises one `CheckpointError` line naming it."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path} does not exist; pass an existing file or run dir "
                              f"to train.resume, or train.resume=auto")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - truncated zips, text files, pickles with code: all unusable
        raise CheckpointError(f"checkpoint {path} is unreadable ({torch_load_problem(exc)}); "
                              f"pick another checkpoint (e.g. an earlier iter_*.pt)") from None
    if not isinstance(payload, dict) or payload.get("format") not in READABLE_FORMATS:
        raise CheckpointError(f"checkpoint {path} is not a pursuit checkpoint (format {FORMAT_VERSION}); "
                              f"pick another file")
    if payload["format"] >= 2 and payload.get("digest") != payload_digest(payload):
        raise CheckpointError(f"checkpoint {path} is corrupted (its content does not match its digest); "
                              f"pick another checkpoint (e.g. an earlier iter_*.pt)")
    bad = first_non_finite_weight(payload)
    if bad is not None:  # a valid digest over NaN weights: evaluated, it "timed out" every episode
        raise CheckpointError(f"checkpoint {path} holds non-finite weights ({bad[0]} has {bad[1]}), so its "
                              f"policy acts on NaN; pick another checkpoint (e.g. an earlier iter_*.pt)")
    return payload


WEIGHT_KEYS = ("policy", "critic", "loss")  # the state dicts a checkpoint's networks load from


def first_non_finite_weight(payload: dict) -> tuple[str, str] | None:
    """The first floating-point tensor of the checkpoint's weights (``policy``, ``critic``,
    ``loss``) that holds a NaN or an infinity, as (``policy['...']``, "NaN" or "inf"); None when
    all are finite. The digest cannot see these: it is recomputed over whatever was saved."""
    for part in WEIGHT_KEYS:
        state = payload.get(part)
        if not isinstance(state, dict):
            continue
        for name, tensor in state.items():
            if not (isinstance(tensor, torch.Tensor) and tensor.is_floating_point()):
                continue
            if not bool(torch.isfinite(tensor).all()):
                return f"{part}[{name!r}]", "NaN" if bool(torch.isnan(tensor).any()) else "inf"
    return None


def compatibility_signature(cfg, obs_dim: int, state_dim: int, n_agents: int, action_dim: int) -> dict:
    """What a set of weights fixes: tensor sizes and the network architecture."""
    return {
        "obs_dim": int(obs_dim),
        "state_dim": int(state_dim),
        "n_agents": int(n_agents),
        "action_dim": int(action_dim),
        "model": cfg.model.name,
        "actor_cells": [int(c) for c in cfg.model.actor_cells],
        "critic_cells": [int(c) for c in cfg.model.critic_cells],
        "gru_hidden": int(cfg.model.gru_hidden) if cfg.model.name == "gru" else None,
        "gru_layers": int(cfg.model.gru_layers) if cfg.model.name == "gru" else None,
        "critic": cfg.algorithm.critic,
        "value_norm": cfg.algorithm.value_norm,
    }


def check_compatible(payload: dict, current: dict, path: str | Path = "checkpoint") -> None:
    """Raise one line naming the first setting where the checkpoint and this config disagree."""
    saved = payload.get("compat", {})
    for key, value in current.items():
        if saved.get(key) != value:
            baseline = payload.get("baseline", "?")
            raise CheckpointError(
                f"checkpoint {path} does not fit this config: {key} is {saved.get(key)!r} there but "
                f"{value!r} here; train with the checkpoint's settings (it was baseline={baseline}) "
                f"or start without train.resume"
            )


# What a resumed run cannot change: the checkpoint's weights, curriculum and random state were made
# under these, so an override would be recorded in the run's config without having happened.
# Everything else (lr, frames, time limit, PPO coefficients, logging) is applied on resume.
FIXED_ON_RESUME = ("seed", "baseline", "env", "model", "algorithm.name", "algorithm.critic",
                   "algorithm.value_norm", "train.num_envs", "train.rollout_steps",
                   "train.curriculum.start_stage", "train.curriculum.visibility_gate")
# Keys under FIXED_ON_RESUME that a resume may change: they change no function the run computes,
# only its rounding (model.fast_tanh: a checkpoint from before the key reads false, and a resume
# with today's default continues it with the fast tanh).
CHANGEABLE_ON_RESUME = ("model.fast_tanh",)


def resume_conflict(stored, current, path: str | Path = "checkpoint") -> None:
    """Raise CheckpointError naming the first key of ``FIXED_ON_RESUME`` on which the run's config
    (``current``) differs from the checkpoint's (``stored``, both omegaconf configs)."""
    def leaves(node, prefix):
        value = OmegaConf.select(node, prefix)
        if OmegaConf.is_dict(value):
            for key in value:
                yield from leaves(node, f"{prefix}.{key}")
        else:
            yield prefix, OmegaConf.to_container(value) if OmegaConf.is_config(value) else value

    for fixed in FIXED_ON_RESUME:
        before = dict(leaves(stored, fixed))
        for key, now in leaves(current, fixed):
            if key in before and before[key] != now and key not in CHANGEABLE_ON_RESUME:
                raise CheckpointError(
                    f"checkpoint {path} was trained with {key}={before[key]!r} and a resume cannot change "
                    f"it to {now!r}; drop that override, or start a fresh run in another hydra.run.dir"
                )


def checkpoint_file(path: str | Path) -> Path | None:
    """A checkpoint named by a file or a run dir: the file itself, or the dir's
    ``checkpoints/last.pt`` (else ``last.pt``); None when there is none. Each command that takes
    a checkpoint (train.resume, pursuit-eval, pursuit-export) reads it through this and words its
    own error."""
    path = Path(path)
    if path.is_dir():
        return next((c for c in (path / "checkpoints" / LAST, path / LAST) if c.is_file()), None)
    return path if path.is_file() else None


def owner(path: str | Path) -> tuple[str, int] | None:
    """(baseline, seed) a checkpoint file says it belongs to; None when it cannot be read or says
    neither (its own load, on resume, says what is wrong with it)."""
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
        return str(payload["baseline"]), int(payload["seed"])
    except Exception:  # noqa: BLE001 - unreadable or another format: no owner to compare
        return None


def resolve_resume(resume: str | None, output_dir: str | Path, baseline: str, seed: int) -> Path | None:
    """Map ``train.resume`` to a checkpoint file.

    ``None``: no resume. A file: itself. A directory: its ``checkpoints/last.pt`` (or ``last.pt``).
    ``"auto"``: the newest ``last.pt`` of an earlier run of the same baseline and seed among the
    sibling run dirs of ``output_dir`` (Hydra's run dirs of one baseline+seed, or the job dirs of one
    sweep); None when there is none, so ``auto`` is also safe for a first launch.
    """
    if resume is None or resume == "":
        return None
    if resume == "auto":
        # An unreadable sibling has no owner: skipped, not fatal.
        candidates = [last for last in Path(output_dir).parent.glob(f"*/checkpoints/{LAST}")
                      if owner(last) == (baseline, seed)]
        return max(candidates, key=lambda p: p.stat().st_mtime, default=None)
    file = checkpoint_file(resume)
    if file is None and Path(resume).is_dir():
        raise CheckpointError(f"train.resume={resume}: the directory holds no checkpoints/{LAST}; "
                              f"pass a checkpoint file")
    if file is None:
        raise CheckpointError(f"train.resume={resume} does not exist; pass an existing checkpoint file, "
                              f"a run dir, or train.resume=auto")
    return file


def running_episodes(env, collector) -> dict:
    """What a resume needs to continue the episodes in flight rather than cut them: the base
    env's game state (`PursuitEnv.episode_state`), every transform's buffers (the gate's step
    counters, an action delay's ring; non-persistent ones included), and the collector's carrier,
    the tensordict it feeds the policy next (observations, a GRU's hidden state). torchrl's
    ``Collector.state_dict`` holds the transforms' persistent state and the policy weights, but not
    the carrier or the env's own state, so those two are read here; ``_carrier`` is private to the
    collector, and this is its one use."""
    buffers = [{name: buf.clone() for name, buf in t.named_buffers(recurse=False)} for t in env.transform]
    return {"env": env.base_env.episode_state(), "transforms": buffers,
            "carrier": [[list(key), value.clone()] for key, value in _leaves(collector._carrier)],
            "batch_size": list(collector._carrier.batch_size)}


def _leaves(td):
    """(key tuple, tensor) of every leaf of a tensordict, nested keys as tuples."""
    return ((key if isinstance(key, tuple) else (key,), value)
            for key, value in td.items(include_nested=True, leaves_only=True))


def continue_episodes(saved: dict | None, env, collector) -> bool:
    """Restore :func:`running_episodes` into a freshly built env and collector. False (nothing
    restored; the caller resets) when there is nothing saved (checkpoint format 2 and earlier) or
    the saved episodes are of another number of sub-envs or another transform stack."""
    carrier = collector._carrier
    # Every check comes before the first write, so a refused restore leaves the fresh state whole.
    if saved is None or list(saved["batch_size"]) != list(carrier.batch_size):
        return False
    if len(saved["transforms"]) != len(env.transform):
        return False
    # The saved carrier also holds the policy's last outputs (action, loc, ...), which a fresh one
    # lacks; what a fresh one holds (the env's outputs) it must hold too.
    if not {key for key, _ in _leaves(carrier)} <= {tuple(key) for key, _ in saved["carrier"]}:
        return False
    env.base_env.load_episode_state(saved["env"])
    for transform, buffers in zip(env.transform, saved["transforms"], strict=True):
        for name in list(transform._buffers):
            value = buffers.get(name)
            setattr(transform, name, None if value is None else value.to(env.device))
    # Written into the carrier the fresh collector built, so its nested batch sizes stay.
    for key, value in saved["carrier"]:
        carrier.set(tuple(key), value.to(carrier.device or value.device))
    return True


# ----- the training payload ---------------------------------------------------------------
def training_payload(cfg, iteration: int, frames: int, compat: dict, policy, critic, loss_module, optim,
                     scheduler, curriculum, env, collector, metrics: dict) -> dict:
    """Everything a resume needs to continue a run exactly (weights, optimiser, schedule,
    curriculum, random state, the episodes in flight) and a reader needs to know what it is."""
    return {
        "iteration": iteration, "frames": frames, "baseline": cfg.baseline.name, "seed": cfg.seed,
        "config": OmegaConf.to_yaml(cfg, resolve=True), "compat": compat,
        "policy": weights(policy), "critic": weights(critic), "loss": weights(loss_module),
        "optimizer": optim.state_dict(), "scheduler": scheduler.state_dict(),
        "curriculum": curriculum.state_dict(), "rng": rng_state(env_generators(env)),
        "episodes": running_episodes(env, collector), "metrics": metrics,
    }  # fmt: skip


def restore_training(payload: dict, path, cfg, stored_cfg, compat: dict, loss_module, optim, scheduler,
                     curriculum) -> tuple[int, int]:
    """Load a checkpoint's training state into a freshly built run, after checking that it fits
    (`compat`, the architecture) and that this run's overrides can be applied (`stored_cfg`, the
    checkpoint's config). Returns (iteration, frames)."""
    check_compatible(payload, compat, path)
    resume_conflict(stored_cfg, cfg, path)
    try:
        loss_module.load_state_dict(payload["loss"])
    except RuntimeError as exc:
        raise CheckpointError(f"checkpoint {path}: weights do not fit this config "
                              f"({str(exc).splitlines()[0]})") from exc
    optim.load_state_dict(payload["optimizer"])
    restore_schedule(scheduler, optim, payload["scheduler"], cfg.train.lr)
    curriculum.load_state_dict(payload["curriculum"])
    note = edited_run_config(path, stored_cfg)
    if note is not None:
        print(f"pursuit-train: {note}", file=sys.stderr)
    return payload["iteration"], payload["frames"]


def edited_run_config(path, stored_cfg) -> str | None:
    """A line when the run folder's ``.hydra/config.yaml`` beside the checkpoint differs from the
    config the checkpoint stores (someone edited it): a resume never reads that file, so which
    config wins is said rather than left to be guessed. None when it matches or is absent."""
    path = Path(path)
    run_dir = path.parent.parent if path.parent.name == "checkpoints" else path.parent
    file = run_dir / ".hydra" / "config.yaml"
    if not file.is_file():
        return None
    wins = ("a resume reads the checkpoint's own config and this command's overrides, never that file; "
            "pass the change as an override (the keys a resume cannot change are refused)")
    try:
        edited = OmegaConf.to_container(OmegaConf.load(file), resolve=True)
    except Exception:  # noqa: BLE001 - an unreadable edit is still an edit nobody reads
        return f"{file} is not readable yaml; {wins}"
    stored = OmegaConf.to_container(stored_cfg, resolve=True)
    key = _first_difference(edited, stored)
    if key is None:
        return None
    return f"{file} differs from the checkpoint's config at {key}; {wins}"


def _first_difference(a, b, prefix: str = "") -> str | None:
    if isinstance(a, dict) and isinstance(b, dict):
        for key in sorted(set(a) | set(b), key=str):
            found = _first_difference(a.get(key), b.get(key), f"{prefix}{key}.")
            if found is not None:
                return found
        return None
    return None if a == b else prefix.rstrip(".")


def resume(run) -> None:
    """Restore the checkpoint a freshly built run (``builders.build_run``) loaded: weights, Adam, the
    lr schedule, the curriculum and the counters (``restore_training``)."""
    run.iteration, run.frames = restore_training(run.payload, run.resume_path, run.cfg, run.stored_cfg,
                                                 run.signature, run.loss_module, run.optim, run.scheduler,
                                                 run.curriculum)


def continue_run(run) -> bool:
    """After the collector is built (which reset the envs): the checkpoint's random state and
    running episodes replace that, so the run continues where the unbroken one is. False (and the
    collector reset) when the checkpoint holds no episodes this env can continue."""
    restore_rng_state(run.payload["rng"], env_generators(run.env))
    if continue_episodes(run.payload.get("episodes"), run.env, run.collector):
        return True
    run.collector.reset()
    return False


def save(run, metrics: dict, periodic: bool) -> Path:
    """Checkpoint a run, with its episodes in flight (a resume continues them, so none is cut)."""
    state = training_payload(run.cfg, run.iteration, run.frames, run.signature, run.policy, run.critic,
                             run.loss_module, run.optim, run.scheduler, run.curriculum, run.env,
                             run.collector, metrics)
    return save_checkpoint(state, run.checkpoint_dir, run.iteration, keep=run.cfg.train.keep_checkpoints,
                           periodic=periodic)


def release_copy(src: str | Path, dst_dir: str | Path) -> Path:
    """Copy a checkpoint to ``dst_dir/last.pt`` without its running episodes (``episodes``, ~1 MB
    at 256 sub-envs, only a resume reads them), re-digested: what `models/` ships. A resume from
    the copy starts fresh episodes."""
    payload = load_checkpoint(src)
    payload.pop("episodes", None)
    return save_checkpoint(payload, dst_dir, int(payload.get("iteration", 0)), periodic=False)
