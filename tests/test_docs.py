"""Every path and module the docs name exists, and every command the README names answers --help."""

from __future__ import annotations

import importlib
import importlib.util
import re
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md")),
        *sorted((ROOT / "benchmarks").glob("*.md"))]
PATH = re.compile(r"(?<![\w/.-])(pursuit/[\w/]+\.py)")
DOTTED = re.compile(r"`(pursuit(?:\.\w+)+)")


def named_paths() -> set[tuple[str, str]]:
    return {(doc.relative_to(ROOT).as_posix(), m) for doc in DOCS for m in PATH.findall(doc.read_text())}


def named_objects() -> set[tuple[str, str]]:
    return {(doc.relative_to(ROOT).as_posix(), m) for doc in DOCS for m in DOTTED.findall(doc.read_text())}


def resolves(dotted: str) -> bool:
    """A module, or an attribute (of an attribute ...) of the longest importable module prefix."""
    parts = dotted.split(".")
    for n in range(len(parts), 0, -1):
        name = ".".join(parts[:n])
        try:
            if importlib.util.find_spec(name) is None:
                continue
        except ModuleNotFoundError:
            continue
        obj = importlib.import_module(name)
        for attr in parts[n:]:
            if not hasattr(obj, attr):
                return False
            obj = getattr(obj, attr)
        return True
    return False


def test_every_path_the_docs_name_exists():
    assert len(named_paths()) > 20  # the scan sees the docs' paths
    missing = sorted(f"{doc}: {path}" for doc, path in named_paths() if not (ROOT / path).exists())
    assert not missing, "paths named in the docs that do not exist: " + "; ".join(missing)


def test_every_module_and_object_the_docs_name_resolves():
    assert len(named_objects()) > 20
    missing = sorted(f"{doc}: {name}" for doc, name in named_objects() if not resolves(name))
    assert not missing, "names in the docs that do not resolve: " + "; ".join(missing)


def test_the_checks_can_fail():
    assert not resolves("pursuit.world.no_such_module") and not resolves("pursuit.world.maps.no_such_name")
    assert resolves("pursuit.world.maps.load_map") and resolves("pursuit.training")


COMMANDS = {"pursuit-train": "pursuit.training.train", "pursuit-eval": "pursuit.evaluation.eval",
            "pursuit-report": "pursuit.reporting.report", "pursuit-render": "pursuit.reporting.render",
            "pursuit-export": "pursuit.training.export", "pursuit-map": "pursuit.world.map",
            "pursuit-sweep": "pursuit.reporting.sweep"}


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_every_readme_command_answers_help(command, monkeypatch, capsys):
    """In this process (the console scripts' module:main mapping is checked in test_imports): the
    command's main with --help prints its help and exits 0."""
    assert command in (ROOT / "README.md").read_text()
    main = importlib.import_module(COMMANDS[command]).main
    monkeypatch.setattr(sys, "argv", [command, "--help"])
    try:
        code = main(["--help"]) if command not in ("pursuit-train",) else main()
    except SystemExit as exit_:
        code = exit_.code
    assert code in (0, None) and capsys.readouterr().out.strip()
