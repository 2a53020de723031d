"""The paper's grid (SPEC §8-§9) from one command: train, evaluate, report, through any Hydra launcher.

Run through the wrappers beside this file (they pick the repo's venv):

    launch/paper_train  LAUNCHER [--root runs/paper] [--baselines a,b] [--seeds 3] [pursuit-train overrides]
    launch/paper_eval   LAUNCHER [--root ...] [--suites main,speed] [--partial] [pursuit-eval overrides]
    launch/paper_report LAUNCHER [--root ...] [--force] [pursuit-report options]

LAUNCHER is basic | joblib | submitit_local | submitit_slurm (conf/hydra/launcher/pursuit_<name>.yaml),
or any other config of the hydra/launcher group; `--launcher NAME` works too. Every command can be
re-run: jobs whose outputs are complete are not launched again. Layout under ROOT (docs/scaling.md):

    train/<baseline>/seed<s>/          one pursuit-train job (checkpoints/last.pt, logs, .hydra/)
    eval/<suite>/<baseline>/seed<s>/   pursuit-eval of that checkpoint on that suite
    eval/<suite>/<scripted>/           a scripted baseline on that suite: apf_pn, apf_pn_g, guidance,
                                       intercept, apf_pn_g_lite
    report/                            pursuit-report over eval/
"""

from __future__ import annotations

import json
import os
import shlex
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

from pursuit.baselines import registry
from pursuit.config import CONF_DIR  # the package's one definition
from pursuit.errors import PursuitError
from pursuit.evaluation.config import SUITES  # SPEC §9, in report order
from pursuit.front_door import run_command

# The grid's rows, from pursuit.baselines.registry: the paper's trained baselines (SPEC §8), and
# the scripted ones evaluated only (the paper's local APF+PN, APF+PN+G on the geodesic guidance,
# GUIDANCE, the residual actors' prior every learned row is read against (SPEC §9), INTERCEPT).
LEARNED = tuple(name for name, b in registry.LEARNED.items() if b.paper_row)
SCRIPTED = tuple(name for name, b in registry.SCRIPTED.items() if b.paper_grid)
LAUNCHERS = ("basic", "joblib", "submitit_local", "submitit_slurm")
DEFAULT_ROOT = "runs/paper"
DEFAULT_SEEDS = 3
# Keys the grid itself sets; a user override of one would break the layout or the skip logic.
RESERVED = {
    "train": ("baseline", "seed", "hydra.sweep.dir", "hydra.sweep.subdir", "hydra/launcher"),
    "eval": ("checkpoint", "baseline", "suite", "hydra.sweep.dir", "hydra.sweep.subdir", "hydra/launcher"),
}
# Job dirs are named by the group choice, so a baseline yaml whose `name` differs still lands in
# train/<choice>/; the checkpoint's own baseline name is what resume=auto matches.
TRAIN_SUBDIR = "${hydra:runtime.choices.baseline}/seed${seed}"
EVAL_SUBDIR = "${hydra:runtime.choices.suite}/${checkpoint}"
SCRIPTED_SUBDIR = "${hydra:runtime.choices.suite}/${hydra:runtime.choices.baseline}"


class LaunchError(PursuitError):
    """Bad arguments or an output folder the grid cannot use; the message names the fix."""


# ---------------------------------------------------------------- arguments


def parse_args(command: str, argv: list[str]) -> dict:
    """Options, the launcher and the pass-through overrides. Hand-rolled rather than argparse because
    overrides (`train.lr=1e-4`, `+experiment=tiny`, `hydra.launcher.n_jobs=8`) pass through as given."""
    opts = {"launcher": None, "root": DEFAULT_ROOT, "baselines": None, "seeds": None, "suites": list(SUITES),
            "partial": False, "scripted": True, "force": False, "dry_run": False, "rest": []}  # fmt: skip
    valued = {"--launcher", "--root", "--baselines", "--seeds", "--suites"}
    flags = {"--partial": ("partial", True), "--no-scripted": ("scripted", False), "--force": ("force", True),
             "--dry-run": ("dry_run", True)}  # fmt: skip
    args = list(argv)
    while args:
        arg = args.pop(0)
        key, eq, inline = arg.partition("=")
        if key in valued:
            if not eq:
                if not args:
                    raise LaunchError(f"{key} needs a value")
                inline = args.pop(0)
            opts[key[2:]] = inline
        elif arg in flags:
            name, value = flags[arg]
            opts[name] = value
        elif arg in ("-h", "--help"):
            print(__doc__)
            sys.exit(0)
        elif arg in ("-m", "--multirun"):
            continue  # the grid is always a multirun
        elif opts["launcher"] is None and "=" not in arg and not arg.startswith("-") and not opts["rest"]:
            opts["launcher"] = arg
        else:
            opts["rest"].append(arg)
    opts["launcher"] = opts["launcher"] or "basic"
    opts["root"] = Path(opts["root"]).expanduser().resolve()
    if isinstance(opts["baselines"], str):
        opts["baselines"] = _names(opts["baselines"], "--baselines")
    if isinstance(opts["seeds"], str):
        opts["seeds"] = parse_seeds(opts["seeds"])
    if isinstance(opts["suites"], str):
        opts["suites"] = _names(opts["suites"], "--suites")
    for suite in opts["suites"]:
        if not (CONF_DIR / "suite" / f"{suite}.yaml").is_file():
            known = sorted(p.stem for p in (CONF_DIR / "suite").glob("*.yaml"))
            raise LaunchError(f"--suites: unknown suite {suite!r}; use some of {', '.join(known)}")
    if command in RESERVED:
        for arg in opts["rest"]:
            key = arg.lstrip("+~").split("=", 1)[0]
            if key in RESERVED[command]:
                raise LaunchError(f"{arg}: the grid sets {key} itself; use LAUNCHER, --root, --baselines, "
                                  f"--seeds or --suites instead")
    return opts


def _names(text: str, option: str) -> list[str]:
    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise LaunchError(f"{option} is empty; give a comma-separated list")
    return names


def parse_seeds(text: str) -> list[int]:
    """`3` means seeds 0, 1, 2; `0,3,4` is a list; `4,` is seed 4 alone."""
    try:
        values = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise LaunchError(f"--seeds={text}: give a count (--seeds 3) or a list (--seeds 0,1,2)") from None
    if len(values) == 1 and "," not in text:
        if values[0] < 1:
            raise LaunchError(f"--seeds={text}: the count must be >= 1")
        return list(range(values[0]))
    if not values or len(set(values)) != len(values) or min(values) < 0:
        raise LaunchError(f"--seeds={text}: give distinct seeds >= 0")
    return values


def launcher_override(name: str) -> str:
    """`hydra/launcher=...` for a launcher name: our pursuit_<name>.yaml when there is one."""
    group = CONF_DIR / "hydra" / "launcher"
    if (group / f"pursuit_{name}.yaml").is_file():
        return f"hydra/launcher=pursuit_{name}"
    if (group / f"{name}.yaml").is_file():
        return f"hydra/launcher={name}"
    raise LaunchError(f"unknown launcher {name!r}; use one of {', '.join(LAUNCHERS)} "
                      f"(or add conf/hydra/launcher/{name}.yaml)")


def split_overrides(overrides: list[str]) -> tuple[list[str], list[str]]:
    """(app overrides, Hydra overrides): only the first kind changes a job's config."""
    hydra = [o for o in overrides if o.lstrip("+~").startswith(("hydra.", "hydra/"))]
    return [o for o in overrides if o not in hydra], hydra


# ---------------------------------------------------------------- grids


def cartesian_groups(pairs) -> list[tuple[list, list]]:
    """Cover a set of (a, b) pairs exactly with few products A x B, one Hydra sweep each.

    Groups the a's by their set of b's (or the b's by their set of a's, whichever needs fewer
    sweeps): a whole grid is one sweep, a grid with a few failed jobs a few sweeps."""
    pairs = sorted(set(pairs))

    def by_first(items):
        rows = defaultdict(set)
        for a, b in items:
            rows[a].add(b)
        groups = defaultdict(list)
        for a, bs in rows.items():
            groups[tuple(sorted(bs))].append(a)
        return sorted((sorted(a_list), list(bs)) for bs, a_list in groups.items())

    rows = by_first(pairs)
    cols = [(a_list, b_list) for b_list, a_list in by_first([(b, a) for a, b in pairs])]
    return rows if len(rows) <= len(cols) else sorted(cols)


def compose(config_name: str, overrides: list[str]):
    """The app's config as a job of the grid would see it (validates the overrides, too)."""
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir
    from hydra.errors import HydraException
    from omegaconf.errors import OmegaConfBaseException

    if config_name == "config":
        import pursuit.config  # noqa: F401 - registers pursuit_schema
    else:
        from pursuit.evaluation.config import register_configs

        register_configs()
    try:
        with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
            return hydra_compose(config_name, overrides=overrides)
    except (HydraException, OmegaConfBaseException) as exc:
        cause = f": {exc.__cause__}" if exc.__cause__ and str(exc.__cause__) not in str(exc) else ""
        text = " ".join(f"{exc}{cause}".split())
        raise LaunchError(f"the overrides {' '.join(overrides)} do not compose: {text}") from None


def planned_iterations(cfg) -> int:
    """Iterations a run of this config trains; the formula of pursuit.training.train.train."""
    frames_per_batch = cfg.train.num_envs * cfg.train.rollout_steps
    return max(1, cfg.train.total_frames // frames_per_batch)


def read_checkpoint(path: Path) -> dict:
    from pursuit.training.checkpoint import CheckpointError, load_checkpoint

    try:
        return load_checkpoint(path)
    except CheckpointError as exc:
        raise LaunchError(f"{exc}; delete {path.parent.parent} to retrain that job") from None


def train_jobs(opts) -> list[dict]:
    """Every (baseline, seed) of the grid with its state: complete, partial (resumed) or new."""
    baselines, seeds = opts["baselines"] or list(LEARNED), opts["seeds"] or list(range(DEFAULT_SEEDS))
    for name in baselines:
        if name in SCRIPTED:
            raise LaunchError(f"--baselines: {name} is scripted, nothing to train; paper_eval evaluates it")
        if not (CONF_DIR / "baseline" / f"{name}.yaml").is_file():
            raise LaunchError(f"--baselines: unknown baseline {name!r}; use some of {', '.join(LEARNED)}")
    app_overrides, _ = split_overrides(opts["rest"])
    jobs = []
    for baseline in baselines:
        cfg = compose("config", [f"baseline={baseline}", f"seed={seeds[0]}", *app_overrides])
        planned = planned_iterations(cfg)
        for seed in seeds:
            job_dir = opts["root"] / "train" / baseline / f"seed{seed}"
            last = job_dir / "checkpoints" / "last.pt"
            done = read_checkpoint(last)["iteration"] if last.is_file() else 0
            state = "complete" if done >= planned else "partial" if last.is_file() else "new"
            jobs.append({"baseline": baseline, "seed": seed, "dir": job_dir, "state": state,
                         "iterations": (done, planned)})  # fmt: skip
    return jobs


def checkpoint_complete(payload: dict) -> bool:
    """Whether a run reached the iterations its own stored config planned."""
    from omegaconf import OmegaConf

    return payload["iteration"] >= planned_iterations(OmegaConf.create(payload["config"]))


def trained_runs(opts) -> tuple[list[dict], list[str]]:
    """The checkpoints under ROOT/train to evaluate, and a note per run left out."""
    train_root = opts["root"] / "train"
    baselines = opts["baselines"] or list(LEARNED)
    runs, notes = [], []
    for baseline in baselines:
        for seed_dir in sorted((train_root / baseline).glob("seed*"), key=lambda p: (len(p.name), p.name)):
            last = seed_dir / "checkpoints" / "last.pt"
            seed = seed_dir.name[4:]
            if not seed.isdigit() or (opts["seeds"] is not None and int(seed) not in opts["seeds"]):
                continue
            if not last.is_file():
                notes.append(f"{baseline}/seed{seed}: no checkpoint yet")
                continue
            payload = read_checkpoint(last)
            if not (opts["partial"] or checkpoint_complete(payload)):
                notes.append(f"{baseline}/seed{seed}: training not finished (iteration "
                             f"{payload['iteration']}); run paper_train, or pass --partial")
                continue
            runs.append({"name": f"{baseline}/seed{seed}", "iteration": payload["iteration"],
                         "frames": payload["frames"]})  # fmt: skip
    return runs, notes


def eval_request(suite: str, app_overrides: list[str]) -> dict:
    """What pursuit-eval records in eval_meta.json for this suite: settings, episodes and seeds."""
    from pursuit.evaluation.config import resolve_counts, suite_settings

    cfg = compose("eval", [f"suite={suite}", *app_overrides])
    episodes, seeds = resolve_counts(cfg.suite, cfg.episodes, cfg.seeds)
    return {"settings": [s.name for s in suite_settings(cfg.suite)], "episodes": episodes, "seeds": seeds}


def eval_state(run_dir: Path, request: dict, source: dict | None) -> tuple[str, str]:
    """(state, why): complete | stale (made with other counts or from another checkpoint) | partial | new."""
    meta_file = run_dir / "eval_meta.json"
    if not meta_file.is_file():
        return "new", ""
    meta = json.loads(meta_file.read_text())
    made_from = {k: meta.get(k) for k in request} | {k: meta.get("source", {}).get(k) for k in source or {}}
    for key, wanted in (request | (source or {})).items():
        if made_from[key] != wanted:
            what = "checkpoint " + key if key in (source or {}) else key
            return "stale", f"{what} is {made_from[key]!r} there, {wanted!r} now"
    return ("complete" if (run_dir / "summary.json").is_file() else "partial"), ""


def eval_jobs(opts) -> tuple[list[dict], list[str]]:
    runs, notes = trained_runs(opts)
    app_overrides, _ = split_overrides(opts["rest"])
    eval_root = opts["root"] / "eval"
    jobs = []
    for suite in opts["suites"]:
        request = eval_request(suite, app_overrides)
        for run in runs:
            run_dir = eval_root / suite / run["name"]
            source = {"iteration": run["iteration"], "frames": run["frames"]}
            state, why = eval_state(run_dir, request, source)
            jobs.append({"suite": suite, "policy": run["name"], "scripted": False, "dir": run_dir,
                         "state": state, "why": why})  # fmt: skip
        for name in SCRIPTED if opts["scripted"] else ():
            run_dir = eval_root / suite / name
            state, why = eval_state(run_dir, request, None)
            jobs.append({"suite": suite, "policy": name, "scripted": True, "dir": run_dir, "state": state,
                         "why": why})  # fmt: skip
    stale = [j for j in jobs if j["state"] == "stale"]
    if stale:
        raise LaunchError(f"{stale[0]['dir']} holds another evaluation ({stale[0]['why']}; {len(stale)} such "
                          "folder(s)); delete them to re-evaluate, or use another --root")
    return jobs, notes


# ---------------------------------------------------------------- commands


def app_executable(name: str) -> str:
    """The console script of this interpreter's environment (the repo's venv via the wrappers)."""
    beside = Path(sys.executable).parent / name
    return str(beside) if beside.is_file() else name


def run_sweeps(app: str, sweeps: list[list[str]], opts, cwd: Path | None = None) -> int:
    """Run each sweep as one `APP -m` call, in order; stop at the first that fails."""
    for overrides in sweeps:
        cmd = [app_executable(app), "-m", *overrides]
        print(("would run: " if opts["dry_run"] else "running: ") + shlex.join(cmd), flush=True)
        if opts["dry_run"]:
            continue
        code = subprocess.run(cmd, cwd=cwd).returncode
        if code != 0:
            print(f"paper: {app} exited with {code}; fix it and re-run, finished jobs are kept",
                  file=sys.stderr)
            return code
    return 0


def summary_line(kind: str, jobs: list[dict]) -> str:
    counts = defaultdict(int)
    for job in jobs:
        counts[job["state"]] += 1
    parts = ", ".join(f"{n} {state}" for state, n in sorted(counts.items()))
    return f"{kind}: {len(jobs)} jobs in the grid ({parts or 'none'})"


def train(opts) -> int:
    jobs = train_jobs(opts)
    todo = [j for j in jobs if j["state"] != "complete"]
    print(summary_line("train", jobs))
    if not todo:
        print(f"train: every job is complete under {opts['root'] / 'train'}; nothing to launch")
        return 0
    resume = [] if any(o.split("=")[0] == "train.resume" for o in opts["rest"]) else ["train.resume=auto"]
    sweeps = [
        [launcher_override(opts["launcher"]), f"baseline={','.join(baselines)}",
         f"seed={','.join(map(str, seeds))}", *resume, f"hydra.sweep.dir={opts['root'] / 'train'}",
         f"hydra.sweep.subdir={TRAIN_SUBDIR}", *opts["rest"]]
        for baselines, seeds in cartesian_groups((j["baseline"], j["seed"]) for j in todo)
    ]  # fmt: skip
    return run_sweeps("pursuit-train", sweeps, opts)


def evaluate(opts) -> int:
    jobs, notes = eval_jobs(opts)
    for note in notes:
        print(f"eval: skipped {note}")
    todo = [j for j in jobs if j["state"] != "complete"]
    print(summary_line("eval", jobs))
    if not todo:
        print(f"eval: every job is complete under {opts['root'] / 'eval'}; nothing to launch")
        return 0
    launcher = launcher_override(opts["launcher"])
    sweep_dir = f"hydra.sweep.dir={opts['root'] / 'eval'}"
    trained = [(j["policy"], j["suite"]) for j in todo if not j["scripted"]]
    scripted = [(j["policy"], j["suite"]) for j in todo if j["scripted"]]
    # checkpoint=<baseline>/seed<s> is a run dir relative to ROOT/train, the cwd of these sweeps,
    # so that the job dir eval/<suite>/<baseline>/seed<s> can be spelled as an interpolation.
    sweeps = [[launcher, f"checkpoint={','.join(policies)}", f"suite={','.join(suites)}", sweep_dir,
               f"hydra.sweep.subdir={EVAL_SUBDIR}", *opts["rest"]]
              for policies, suites in cartesian_groups(trained)]  # fmt: skip
    code = run_sweeps("pursuit-eval", sweeps, opts, cwd=opts["root"] / "train") if sweeps else 0
    if code == 0 and scripted:
        sweeps = [[launcher, f"baseline={','.join(policies)}", f"suite={','.join(suites)}", sweep_dir,
                   f"hydra.sweep.subdir={SCRIPTED_SUBDIR}", *opts["rest"]]
                  for policies, suites in cartesian_groups(scripted)]  # fmt: skip
        code = run_sweeps("pursuit-eval", sweeps, opts)
    return code


def report(opts) -> int:
    eval_root, out = opts["root"] / "eval", opts["root"] / "report"
    summaries = sorted(eval_root.glob("*/**/summary.json"))
    summaries = [s for s in summaries if (s.parent / "eval_meta.json").is_file()]
    if not summaries:
        raise LaunchError(f"no finished evaluation under {eval_root}; run launch/paper_eval first")
    if opts["launcher"] != "basic":
        print(f"report: runs here (one short CPU process), not through the {opts['launcher']} launcher")
    markdown = out / "report.md"
    newest = max(s.stat().st_mtime for s in summaries)
    if markdown.is_file() and markdown.stat().st_mtime >= newest and not opts["force"]:
        print(f"report: {markdown} is newer than all {len(summaries)} evaluations; nothing to do "
              "(--force redoes it)")
        return 0
    cmd = [app_executable("pursuit-report"), str(eval_root), "--out", str(out), *opts["rest"]]
    print(("would run: " if opts["dry_run"] else "running: ") + shlex.join(cmd), flush=True)
    return 0 if opts["dry_run"] else subprocess.run(cmd).returncode


COMMANDS = {"train": train, "eval": evaluate, "report": report}


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if not argv or argv[0] not in COMMANDS:
        print(f"paper: first argument must be one of {', '.join(COMMANDS)}", file=sys.stderr)
        return 2
    command = argv[0]
    os.environ.setdefault("WANDB_SILENT", "true")
    code = 0

    def body() -> None:
        nonlocal code
        opts = parse_args(command, argv[1:])
        if opts["launcher"]:
            launcher_override(opts["launcher"])  # an unknown launcher fails before any work
        code = COMMANDS[command](opts)

    return run_command(f"paper_{command}", body) or code


if __name__ == "__main__":
    sys.exit(main())
