import argparse
import json
import subprocess
import sys

import pytest

from bothrow.cli import build_parser, main
from bothrow.commands._common import preset_names

#: Every --help a user can ask for.
HELPS = [
    [],
    ["demo"],
    ["learn"],
    ["runs"],
    ["dashboard"],
    ["study"],
    ["map"],
    ["emulate"],
    ["camera"],
    ["camera", "calibrate"],
    ["camera", "snapshot"],
]


HEAVY = ("torch", "botorch", "gpytorch", "matplotlib", "cv2", "scipy", "numpy", "rich")


def _parsers(parser, path=("bothrow",)):
    yield " ".join(path), parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _parsers(sub, (*path, name))


def test_help_imports_none_of_the_heavy_libraries():
    # One fresh interpreter answers every --help; none may load torch & co (they take seconds).
    code = (
        "import contextlib, io, json, sys\n"
        "from bothrow.cli import main\n"
        f"for args in {HELPS!r}:\n"
        "    with contextlib.redirect_stdout(io.StringIO()), contextlib.suppress(SystemExit):\n"
        "        main([*args, '--help'])\n"
        f"print(json.dumps(sorted(m for m in {HEAVY!r} if m in sys.modules)))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout
    assert json.loads(out.splitlines()[-1]) == []


@pytest.mark.parametrize("args", HELPS, ids=lambda a: " ".join(a) or "bothrow")
def test_every_help_answers(args, capsys):
    with pytest.raises(SystemExit) as exit_:
        main([*args, "--help"])
    assert exit_.value.code == 0
    assert capsys.readouterr().out.startswith("usage: bothrow")


def test_every_option_that_takes_a_value_shows_its_default():
    missing = []
    for where, parser in _parsers(build_parser()):
        formatter = parser._get_formatter()
        for action in parser._actions:
            if not action.option_strings or action.nargs == 0 or action.required:
                continue
            if "default" not in formatter._expand_help(action):
                missing.append(f"{where} {action.option_strings[0]}")
    assert missing == []


@pytest.mark.parametrize("command", ["learn", "demo", "map"])
def test_preset_help_is_the_registry(command, capsys, monkeypatch):
    monkeypatch.setenv("COLUMNS", "10000")  # one line per option: no name split at a hyphen
    with pytest.raises(SystemExit):
        main([command, "--help"])
    (line,) = [x for x in capsys.readouterr().out.splitlines() if x.strip().startswith("--preset")]
    assert f"one of {', '.join(preset_names())} (default " in line


def test_study_help_lists_the_studies(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["study", "--help"])
    assert exit_.value.code == 0
    out = capsys.readouterr().out
    assert "usage: bothrow study" in out and "sample-efficiency" in out


@pytest.mark.parametrize(
    "args",
    [
        ["learn", "--throws", "2", "--store", "{tmp}/t.db"],
        ["demo", "--out", "{tmp}/demo"],
        ["map", "--cell", "sim:projectile", "--throws", "2", "--out", "{tmp}/maps"],
    ],
    ids=["learn", "demo", "map"],
)
def test_an_unknown_preset_is_a_usage_error_that_creates_nothing(tmp_path, capsys, args):
    args = [a.format(tmp=tmp_path) for a in args] + ["--preset", "gp-usb"]
    with pytest.raises(SystemExit) as exit_:
        main(args)
    assert exit_.value.code == 2
    assert "unknown preset 'gp-usb'; known: " in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []
