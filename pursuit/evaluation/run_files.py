"""An evaluation folder's JSON files: written atomically, read with one line for a damaged one,
and the resume check (an earlier evaluation's settings must be this one's)."""

from __future__ import annotations

import json
from pathlib import Path

from pursuit.evaluation.config import EvalConfigError


def write_json(obj, path: Path) -> None:
    """``obj`` as JSON at ``path``, atomically (a kill mid-write leaves the previous file)."""
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(obj, indent=2, allow_nan=False) + "\n")
    tmp.replace(path)


def read_json(path: Path, fix: str) -> dict:
    """A JSON object this evaluation wrote earlier; one line naming the file and ``fix`` when it
    is damaged (the writes are atomic, so only an edit or another program damages one)."""
    try:
        value = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise EvalConfigError(f"{path} is damaged ({type(err).__name__}); {fix}") from None
    if not isinstance(value, dict):
        raise EvalConfigError(f"{path} is damaged (not a JSON object); {fix}")
    return value


def check_resume(out_dir: Path, meta: dict) -> None:
    """Refuse a folder whose earlier evaluation had other settings; write this one's meta."""
    path = out_dir / "eval_meta.json"
    if path.is_file():
        old = read_json(path, "delete it to evaluate into this folder afresh, or use a new hydra.run.dir")
        diff = [k for k in meta if old.get(k) != meta[k]]
        if diff:
            k = diff[0]
            raise EvalConfigError(
                f"{out_dir} holds an evaluation with {k}={old.get(k)!r}, not {meta[k]!r}; "
                "resume with the same settings or use a new hydra.run.dir"
            )
    out_dir.mkdir(parents=True, exist_ok=True)
    write_json(meta, path)
