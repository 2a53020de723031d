"""`pursuit-export checkpoint=PATH`: the trained actor as TorchScript and ONNX, checked for parity.

    pursuit-export checkpoint=outputs/train/ours_lite_s0/<time>/checkpoints/last.pt
    pursuit-export checkpoint=RUN_DIR out=deploy/ours_lite opset=18 check_steps=64

The exported actor is the deterministic policy of evaluation: the TanhNormal's deterministic sample,
tanh(loc) (then scaled to the action bounds when those are not [-1, 1]). One agent or a batch of
agents per call (all agents share the parameters; the observation's one-hot ID tells them apart):

    MLP actor: action = actor(observation)                          [B, F] -> [B, 4]
    GRU actor: action, next_hidden = actor(observation, hidden)     [B, F], [B, L, H] -> [B, 4], [B, L, H]

For the GRU, `hidden` is zeros at the start of an episode and the returned `next_hidden` afterwards.
Actions are in [-1, 1]; multiply by `export_meta.json`'s `action_scale` for body-frame m/s and rad/s.

Files in `out` (default `<checkpoint's run dir>/export`): actor.pt (TorchScript, for libtorch; torch
deprecates it since 2.9 but still loads it), actor.pt2 (torch.export, its successor), actor.onnx,
export_meta.json (shapes, observation blocks, action scale, parity errors), parity_observations.npz
(the observations, hidden states and torchrl actions the parity check used; `check_parity` re-runs it).
"""

from __future__ import annotations

import copy
import json
import logging
import math
import sys
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import GRUModule, IndependentNormal, MultiAgentMLP, TanhNormal

from pursuit.cli_args import parse_key_values
from pursuit.config import observation_blocks
from pursuit.env.keys import ACTION, HIDDEN, OBS
from pursuit.env.layout import OBS_LAYOUT
from pursuit.errors import PursuitError
from pursuit.extras import require_extra
from pursuit.front_door import run_command
from pursuit.training.builders import config_from_yaml, make_env, policy_from_checkpoint
from pursuit.training.checkpoint import LAST, checkpoint_file, load_checkpoint
from pursuit.training.models import ClippedNormal, GuidancePrior, ResidualCommand

PROG = "pursuit-export"
TANH_LIMIT = 1.0 - torch.finfo(torch.float32).resolution  # torchrl's safe tanh clamps at this


class ExportError(PursuitError):
    """An actor or request that cannot be exported; the message names the input and the fix."""


class _DeterministicHead(nn.Module):
    """MLP output [..., 2A] -> TanhNormal deterministic sample [..., A], as torchrl computes it."""

    def __init__(self, mlp: nn.Module, action_dim: int, low: torch.Tensor, high: torch.Tensor,
                 tanh_loc: bool, upscale: float, prior: nn.Module | None = None,
                 residual: nn.Module | None = None, clip: bool = False):
        super().__init__()
        self.mlp = mlp
        self.residual = residual  # models.ResidualCommand of an action-form residual actor
        self.clip = clip  # its ClippedNormal's deterministic action is the clipped mean
        self.prior = prior  # models.GuidancePrior of a residual actor: adds its command to the loc
        self.action_dim = action_dim
        self.tanh_loc = tanh_loc
        self.upscale = float(upscale)
        self.rescale = bool(((low != -1.0) | (high != 1.0)).any())
        self.register_buffer("centre", ((high + low) / 2).float())
        self.register_buffer("half_range", ((high - low) / 2).float())

    def forward(self, features: torch.Tensor, observation: torch.Tensor) -> torch.Tensor:
        if self.residual is not None:
            # The action form: the Normal's mean, command + scale * tanh(net), as torchrl's
            # deterministic action is; the env (or the drone's driver) clips it to [-1, 1].
            mean = self.residual(observation, self.mlp(features))[0]
            return mean.clamp(-1.0, 1.0) if self.clip else mean
        loc = self.mlp(features)[..., : self.action_dim]  # NormalParamExtractor: loc is the first half
        if self.prior is not None:
            loc = self.prior(observation, loc)
        if self.tanh_loc:
            loc = torch.tanh(loc / self.upscale) * self.upscale
        action = torch.tanh(loc).clamp(-TANH_LIMIT, TANH_LIMIT)
        if self.rescale:
            action = self.centre + self.half_range * action
        return action


class MLPActorExport(nn.Module):
    def __init__(self, head: _DeterministicHead):
        super().__init__()
        self.head = head

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        return self.head(observation, observation)


class GRUActorExport(nn.Module):
    """One recurrent step; the hidden state is [B, layers, hidden] like torchrl's GRUModule keeps it."""

    def __init__(self, gru: nn.GRU, head: _DeterministicHead):
        super().__init__()
        self.gru = gru
        self.head = head

    def forward(self, observation: torch.Tensor, hidden: torch.Tensor):
        features, next_hidden = self.gru(observation.unsqueeze(1), hidden.transpose(0, 1).contiguous())
        return self.head(features[:, 0], observation), next_hidden.transpose(0, 1)


def deterministic_actor(policy) -> nn.Module:
    """The plain `nn.Module` of a `pursuit.training.models.make_actor` policy's deterministic action."""

    mlps = [m for m in policy.modules() if isinstance(m, MultiAgentMLP)]
    grus = [m for m in policy.modules() if isinstance(m, GRUModule)]
    probabilistic = [m for m in policy.modules() if hasattr(m, "distribution_class")]
    if len(mlps) != 1 or len(grus) > 1 or len(probabilistic) != 1:
        raise ExportError("the policy is not a pursuit actor (one MultiAgentMLP head, at most one GRU)")
    mlp, dist = mlps[0], probabilistic[0]
    if not mlp.share_params or mlp.centralized:
        raise ExportError("only a decentralised actor with shared parameters exports as one network")
    residuals = [m for m in policy.modules() if isinstance(m, ResidualCommand)]
    net = mlp.get_stateful_net(copy=True)
    if residuals:
        if dist.distribution_class not in (IndependentNormal, ClippedNormal):
            raise ExportError(f"the residual actor's distribution is {dist.distribution_class.__name__}, "
                              "not IndependentNormal or ClippedNormal")
        action_dim = net[-1].out_features
        ones = torch.ones(action_dim)
        head = _DeterministicHead(net, action_dim, -ones, ones, False, 1.0,
                                  residual=copy.deepcopy(residuals[0]).cpu(),
                                  clip=dist.distribution_class is ClippedNormal)
        if grus:
            return GRUActorExport(copy.deepcopy(grus[0].gru), head).cpu().eval()
        return MLPActorExport(head).cpu().eval()
    if dist.distribution_class is not TanhNormal:
        raise ExportError(f"the actor's distribution is {dist.distribution_class.__name__}, not TanhNormal")
    kwargs = dict(dist.distribution_kwargs)
    action_dim = net[-1].out_features // 2
    low = torch.as_tensor(kwargs.get("low", -1.0), dtype=torch.float32).cpu().expand(action_dim)
    high = torch.as_tensor(kwargs.get("high", 1.0), dtype=torch.float32).cpu().expand(action_dim)
    priors = [m for m in policy.modules() if isinstance(m, GuidancePrior)]
    head = _DeterministicHead(net, action_dim, low, high, kwargs.get("tanh_loc", False),
                              kwargs.get("upscale", 5.0), copy.deepcopy(priors[0]).cpu() if priors else None)
    if grus:
        return GRUActorExport(copy.deepcopy(grus[0].gru), head).cpu().eval()
    return MLPActorExport(head).cpu().eval()


# ----- recorded observations and parity -----------------------------------------------------
def record_observations(env, policy, steps: int) -> dict[str, np.ndarray]:
    """Observations [S, B, F] (B = envs x agents), hidden states [S, B, L, H] for a GRU, and the
    torchrl policy's deterministic actions [S, B, A], from `steps` steps of `env` with `policy`."""
    keys = {"observation": OBS, "action": ACTION, "hidden": HIDDEN}
    rows: dict[str, list[torch.Tensor]] = {k: [] for k in keys}
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        td = env.reset()
        for _ in range(steps):
            td = policy(td)
            for name, key in keys.items():
                if key in td.keys(True):
                    rows[name].append(td.get(key).flatten(0, 1).detach().cpu().float())  # [E*n, ...]
            td = env.step(td)
            # Project choice: restart every sub-env when one ends (a full reset, no partial-reset path).
            td = env.reset() if bool(td["next", "done"].any()) else env.step_mdp(td)
    return {name: torch.stack(r).numpy() for name, r in rows.items() if r}


def _torch_inputs(record: dict, s: int):
    obs = torch.from_numpy(record["observation"][s])
    return (obs, torch.from_numpy(record["hidden"][s])) if "hidden" in record else (obs,)


def check_parity(module_or_path, record: dict) -> float:
    """Largest |action - recorded torchrl action| over the record, for a module, a TorchScript (.pt),
    torch.export (.pt2) or ONNX (.onnx, onnxruntime) file; `record` as `record_observations` returns."""
    path = Path(module_or_path) if isinstance(module_or_path, str | Path) else None
    if path is not None and path.suffix == ".onnx":

        ort = require_extra("onnxruntime", "export", "the ONNX parity check")

        session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
        names = [i.name for i in session.get_inputs()]

        def act(s):
            feeds = {"observation": record["observation"][s]}
            if "hidden" in names:
                feeds["hidden"] = record["hidden"][s]
            return session.run(["action"], feeds)[0]
    else:
        if path is None:
            module = module_or_path
        elif path.suffix == ".pt2":
            module = torch.export.load(str(path)).module()
        else:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", DeprecationWarning)
                module = torch.jit.load(str(path))

        def act(s):
            with torch.no_grad():
                out = module(*_torch_inputs(record, s))
            return (out[0] if isinstance(out, tuple) else out).numpy()

    # np.max, not max(): Python's max keeps its first value against a later NaN, which hid it
    return float(np.max([np.abs(act(s) - record["action"][s]).max() for s in range(len(record["action"]))]))


# ----- export -----------------------------------------------------------------------------
@dataclass
class ExportConfig:
    checkpoint: str | None = None  # a checkpoint file, or a run dir holding checkpoints/last.pt
    out: str | None = None  # default: <run dir>/export
    opset: int = 18
    check_envs: int = 4  # sub-environments of the parity rollout
    check_steps: int = 32  # env steps of the parity rollout
    atol: float = 1e-5  # largest |ONNX - torch| accepted, in (0, MAX_ATOL]


MAX_ATOL = 1e-2  # 0.5 % of the action range: a larger error is another policy, not a rounding


def resolve_checkpoint(path: str | Path) -> Path:
    file = checkpoint_file(path)
    if file is None:
        raise ExportError(f"checkpoint={path} is not a checkpoint file or a run dir holding "
                          f"checkpoints/{LAST}; pass an existing one")
    return file


def _observation_meta(cfg) -> dict:
    names = set(observation_blocks(cfg))
    blocks, pos = [], 0
    for b in OBS_LAYOUT:
        if b.name in names:
            blocks.append({"name": b.name, "slice": [pos, pos + b.size], "full_slice": [b.start, b.stop],
                           "description": b.description})
            pos += b.size
    return {"dim": pos, "blocks": blocks}


def _onnx_export(module: nn.Module, example: tuple, path: Path, opset: int, recurrent: bool) -> None:
    onnx = _require_onnx()
    batch = torch.export.Dim("batch")
    names = ["observation", "hidden"] if recurrent else ["observation"]
    outputs = ["action", "next_hidden"] if recurrent else ["action"]
    quiet = logging.getLogger("torch.onnx")
    level = quiet.level
    quiet.setLevel(logging.ERROR)  # "torchvision is not installed" lines: nothing here uses it
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the exporter's own deprecation chatter, not ours to fix
        try:
            torch.onnx.export(module, example, str(path), input_names=names, output_names=outputs,
                              dynamic_shapes=tuple({0: batch} for _ in example), opset_version=opset,
                              dynamo=True, verbose=False)
        finally:
            quiet.setLevel(level)
    # The exporter writes the weights beside the graph (`<name>.data`), and a copy of the .onnx alone
    # then fails to load. These models are a few hundred KB, far under protobuf's 2 GB limit, so
    # they are folded back into one self-contained file.
    data = path.with_name(path.name + ".data")
    model = onnx.load(str(path), load_external_data=True)
    onnx.save_model(model, str(path), save_as_external_data=False)
    data.unlink(missing_ok=True)
    written = next((int(o.version) for o in model.opset_import if o.domain in ("", "ai.onnx")), None)
    if written != opset:  # the exporter may fall back to another opset; the meta must say which
        raise ExportError(f"asked for opset={opset}, but torch's exporter wrote opset {written}; "
                          f"export with opset={written}")


def export_actor(checkpoint: str | Path, out_dir: str | Path | None = None, *, opset: int = 18,
                 check_envs: int = 4, check_steps: int = 32, atol: float = 1e-5) -> dict:
    """Write actor.pt, actor.onnx, export_meta.json and parity_observations.npz; returns the meta.

    Raises `ExportError` when TorchScript or ONNX disagree with the torchrl policy by more than
    `atol` on the recorded observations."""
    check_opset(opset)  # and the ONNX modules are installed, before any file is written
    file = resolve_checkpoint(checkpoint)
    payload = load_checkpoint(file)
    cfg = config_from_yaml(payload["config"])
    out = Path(out_dir) if out_dir else file.parent.parent / "export"
    out.mkdir(parents=True, exist_ok=True)
    env = make_env(cfg, num_envs=check_envs, device="cpu", training=False)
    try:
        env.set_seed(int(cfg.seed) + 54321)
        policy, _ = policy_from_checkpoint(file, env=env)
        record = record_observations(env, policy, check_steps)
    finally:
        env.close()
    module = deterministic_actor(policy)
    recurrent = isinstance(module, GRUActorExport)
    example = _torch_inputs(record, 0)
    with torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # TorchScript is deprecated, still loadable
        torch.jit.trace(module, example).save(str(out / "actor.pt"))
        # nn.GRU's cached flat weights make torch.export warn; they are the parameters, read-only here
        warnings.simplefilter("ignore", UserWarning)
        batch = torch.export.Dim("batch")
        program = torch.export.export(module, example, dynamic_shapes=tuple({0: batch} for _ in example))
    torch.export.save(program, str(out / "actor.pt2"))
    _onnx_export(module, example, out / "actor.onnx", opset, recurrent)
    np.savez_compressed(out / "parity_observations.npz", **record)
    errors = {"torch": check_parity(module, record), "torchscript": check_parity(out / "actor.pt", record),
              "torch_export": check_parity(out / "actor.pt2", record),
              "onnx": check_parity(out / "actor.onnx", record)}
    env_cfg = cfg.env
    meta = {
        "checkpoint": str(file.resolve()), "baseline": str(cfg.baseline.name),
        "frames": payload.get("frames"), "model": str(cfg.model.name), "observation": _observation_meta(cfg),
        "inputs": {"observation": ["batch", record["observation"].shape[-1]]},
        "outputs": {"action": ["batch", record["action"].shape[-1]]},
        "action_scale": [*map(float, env_cfg.max_speed), float(env_cfg.yaw_rate_max)],
        "action_units": ["m/s body x", "m/s body y", "m/s body z", "rad/s yaw rate"],
        "dt": float(env_cfg.dt), "opset": opset, "parity_max_abs_error": errors, "parity_atol": atol,
        "parity_samples": int(np.prod(record["action"].shape[:2])),
    }  # fmt: skip
    if recurrent:
        shape = ["batch", *record["hidden"].shape[2:]]
        meta["inputs"]["hidden"] = shape
        meta["outputs"]["next_hidden"] = shape
        meta["hidden_note"] = "zeros at an episode start, then the previous call's next_hidden"
    (out / "export_meta.json").write_text(json.dumps(meta, indent=2) + "\n")
    worst = parity_failure(errors, atol)
    if worst is not None:
        raise ExportError(f"{worst} actions differ from the torchrl policy by {errors[worst]:.2e}, not <= "
                          f"atol={atol}; see {out / 'export_meta.json'}")
    meta["out"] = str(out)
    return meta


def parity_failure(errors: dict[str, float], atol: float) -> str | None:
    """The format whose largest action error is not within ``atol`` (the largest such, a NaN first),
    or None when all are. ``error > atol`` is False for NaN, which passed a NaN policy's export."""
    failed = [name for name, error in errors.items() if not error <= atol]
    return max(failed, key=lambda name: math.inf if math.isnan(errors[name]) else errors[name], default=None)


def parse_args(argv: list[str]):
    cfg = parse_key_values(ExportConfig, argv, ExportError, "checkpoint=RUN/checkpoints/last.pt")
    if not cfg.checkpoint:
        raise ExportError("nothing to export: give checkpoint=PATH (a checkpoint file or a training run dir)")
    if cfg.check_envs < 1 or cfg.check_steps < 1:
        raise ExportError("check_envs and check_steps must be >= 1")
    if not (0.0 < cfg.atol <= MAX_ATOL):  # NaN fails this too: a NaN tolerance accepts no error and
        # every comparison with it is False, which switched the parity check off
        raise ExportError(f"atol={cfg.atol} must be in (0, {MAX_ATOL:g}] (actions lie in [-1, 1]); "
                          f"e.g. atol=1e-5")
    check_opset(cfg.opset)
    return cfg


MIN_OPSET = 18  # torch.onnx's exporter (dynamo=True) writes opset 18 and later


def check_opset(opset: int) -> None:
    """One line unless ``opset`` is one the exporter can write and the installed onnx can read."""
    onnx = _require_onnx()
    newest = int(onnx.defs.onnx_opset_version())
    if not MIN_OPSET <= opset <= newest:
        raise ExportError(f"opset={opset} is out of range: torch's exporter writes opsets {MIN_OPSET} to "
                          f"{newest} (the installed onnx's newest); e.g. opset={MIN_OPSET}")


def _require_onnx():
    """Every module ONNX export needs, before anything is written (a missing one used to leave
    actor.pt and actor.pt2 without export_meta.json)."""
    onnx = require_extra("onnx", "export", "ONNX export")
    require_extra("onnxscript", "export", "ONNX export")
    require_extra("onnxruntime", "export", "the ONNX parity check")
    return onnx


def main(argv: list[str] | None = None) -> int:
    def body(args: list[str]) -> str:
        cfg = parse_args(args)
        meta = export_actor(cfg.checkpoint, cfg.out, opset=cfg.opset, check_envs=cfg.check_envs,
                            check_steps=cfg.check_steps, atol=cfg.atol)
        errors = ", ".join(f"{k} {v:.1e}" for k, v in meta["parity_max_abs_error"].items())
        return (f"wrote {meta['out']}/actor.pt, actor.pt2 and actor.onnx ({meta['model']}, "
                f"{meta['observation']['dim']}-D observation); max |action - torchrl| {errors}")

    argv = sys.argv[1:] if argv is None else list(argv)
    return run_command(PROG, lambda: f"{PROG}: {body(argv)}", doc=__doc__, argv=argv, missing_extra="export")


if __name__ == "__main__":
    sys.exit(main())
