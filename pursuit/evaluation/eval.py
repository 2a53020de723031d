"""The `pursuit-eval` Hydra app: turns conf/eval.yaml into a `PolicySource`, a suite and a tracker.

Kept apart from `pursuit.evaluation.evaluate` (the batched evaluation itself, usable from Python
without Hydra).
"""

from __future__ import annotations

import sys
from pathlib import Path

import torch
from omegaconf import OmegaConf

from pursuit.config import CONF_DIR
from pursuit.config.checks import unknown_key
from pursuit.devices import resolve_device
from pursuit.env.config import first_non_finite
from pursuit.evaluation.config import (
    SUITES,
    EvalAppConfig,
    EvalConfigError,
    check_stats,
    register_configs,
)
from pursuit.evaluation.evaluate import evaluate_suite
from pursuit.evaluation.policies import PolicySource, checkpoint_source, scripted_source
from pursuit.evaluation.tracker import Tracker
from pursuit.front_door import run_hydra
from pursuit.names import check_override_names, plain_name


def _source(cfg) -> PolicySource:
    baseline = cfg.baseline.name
    if cfg.checkpoint and baseline:
        raise EvalConfigError("give checkpoint=PATH or baseline=NAME, not both")
    if cfg.checkpoint:
        return checkpoint_source(cfg.checkpoint, cfg.device)
    # GUIDANCE's prior, as an older row had it: baseline.prior_yaw_gain, baseline.prior_brake.
    prior = {key: cfg.baseline.get(key) for key in ("prior_yaw_gain", "prior_brake")}
    prior = {key: value for key, value in prior.items() if value is not None}
    for key, value in prior.items():
        if baseline != "guidance":
            raise EvalConfigError(f"baseline.{key}={value} is GUIDANCE's; use it with baseline=guidance")
    if baseline:
        source = scripted_source(str(baseline))
        for key, value in prior.items():
            value = float(value) if key == "prior_yaw_gain" else bool(value)
            source.config.model[key] = value
            source.meta[key] = value
        return source
    raise EvalConfigError("nothing to evaluate: give checkpoint=PATH or baseline=apf_pn")


def check_settings(cfg) -> None:
    """What composition lets through and nothing later checks before it runs: a key the schema lacks
    (``+foo.bar=1`` ran and ignored it), NaN, names that become paths, the bootstrap's settings,
    the thread count. Counts and seeds are `resolve_counts`'s."""
    unknown = unknown_key(cfg, EvalAppConfig)
    if unknown is not None:
        hint = f"did you mean {unknown[1]}?" if unknown[1] else "see docs/evaluation.md for the keys"
        raise EvalConfigError(f"{unknown[0]} is not a pursuit-eval key ({hint}); remove it")
    bad = first_non_finite(cfg)
    if bad is not None:  # before anything runs: NaN passes every range check it should fail
        raise EvalConfigError(f"{bad[0]}={bad[1]} is not a finite number; pass a real value")
    plain_name(cfg.suite.name, "suite.name")  # the default run folder is outputs/eval/<suite.name>
    if cfg.method is not None:
        plain_name(cfg.method, "method")
    stats = cfg.stats
    check_stats(stats.n_boot, stats.confidence, stats.ci, stats.std_ddof, stats.rng_seed)
    if not 0 <= cfg.threads <= MAX_THREADS:
        raise EvalConfigError(f"threads={cfg.threads} must be 0 (torch's default) to {MAX_THREADS} "
                              f"intra-op threads; e.g. threads=1")


MAX_THREADS = 1024  # torch.set_num_threads takes more, but no machine this runs on has more cores


def run(cfg, run_dir: Path) -> dict:
    check_settings(cfg)
    resolve_device(cfg.device)
    if cfg.threads:
        torch.set_num_threads(int(cfg.threads))
    source = _source(cfg)
    if cfg.method:
        source.method = str(cfg.method)
    plain_name(source.method, "method")  # the tracker's run and the report's files are named by it
    plain = OmegaConf.to_container(cfg, resolve=True)
    tracker = Tracker(
        cfg.tracker, run_dir, f"eval-{source.method}-{cfg.suite.name}", plain, group=source.method
    )
    try:
        summaries = evaluate_suite(
            source, cfg.suite, run_dir, episodes=cfg.episodes, seeds=cfg.seeds,
            env_overrides=OmegaConf.to_container(cfg.env), deterministic=cfg.deterministic,
            device=cfg.device, seed_offset=cfg.seed_offset, tracker=tracker, compact=cfg.compact,
            pack=cfg.pack,
            stats={"n_boot": cfg.stats.n_boot, "confidence": cfg.stats.confidence, "ci": cfg.stats.ci,
                   "ddof": cfg.stats.std_ddof, "rng_seed": cfg.stats.rng_seed},
        )  # fmt: skip
    finally:
        tracker.close()
    print(summary_table(summaries, f"{source.method} on suite {cfg.suite.name}", run_dir), flush=True)
    return summaries


TABLE_METRICS = ("success", "collision", "timeout", "steps")


def summary_table(summaries: dict, title: str, run_dir: Path) -> str:
    """The run's last lines: per setting, each metric's mean ± std over seeds and its bootstrap CI
    (summary.json's figures), and where the tables are."""
    def cell(metric: str, stats: dict) -> str:
        if stats.get("mean") is None:
            return "n/a"
        digits = 1 if metric == "steps" else 3  # steps, or a rate
        std = "" if stats.get("std") is None else f" ± {stats['std']:.{digits}f}"
        ci = "" if stats.get("ci_low") is None else \
            f" [{stats['ci_low']:.{digits}f}, {stats['ci_high']:.{digits}f}]"
        return f"{stats['mean']:.{digits}f}{std}{ci}"

    rows = [["setting", "episodes", *TABLE_METRICS]]
    for name, summary in summaries.items():
        cells = [cell(m, summary["metrics"][m]) for m in TABLE_METRICS]
        rows.append([name, str(summary["episodes"]), *cells])
    widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]))]
    lines = ["  ".join(text.ljust(width) for text, width in zip(row, widths)).rstrip() for row in rows]
    confidence = next(iter(summaries.values()), {}).get("confidence", 0.95)
    return "\n".join([f"pursuit-eval: {title} (mean ± std over seeds [{confidence:.0%} bootstrap CI]):",
                      *lines, f"pursuit-eval: episodes and summaries in {run_dir}"])


def _precheck(argv: list[str]) -> None:
    """Errors Hydra would report as a multi-line trace, caught here as one line, and names Hydra
    would make the run folder from before `run` checks them."""
    check_override_names(argv, ("suite", "baseline", "suite.name", "method"))
    for arg in argv:
        if arg.startswith("baseline="):
            for name in arg.split("=", 1)[1].split(","):
                scripted_source(name)  # raises for a trained baseline
        if arg.startswith("suite="):
            names = arg.split("=", 1)[1].split(",")
            known = sorted(p.stem for p in (CONF_DIR / "suite").glob("*.yaml")) or list(SUITES)
            for name in names:
                if name not in known:
                    raise EvalConfigError(f"unknown suite {name!r}; use one of {', '.join(known)}")


def _precheck_and_register(argv: list[str]) -> None:
    _precheck(argv)
    register_configs()


def run_app(argv: list[str]) -> int:
    """The app on ``argv`` through the front door: bad input prints one line and returns 2."""
    return run_hydra("pursuit-eval", CONF_DIR, "eval", run, argv, precheck=_precheck_and_register)


def main(argv: list[str] | None = None) -> int:
    """Console entry point (`pursuit-eval`): Hydra app over conf/eval.yaml; bad input prints one
    line and exits 2."""
    return run_app(sys.argv[1:] if argv is None else argv)


if __name__ == "__main__":
    sys.exit(main())
