"""One CLI convention (docs/cli.md): every command of ``negobs``, walked from click's tree.

Each command's ``--help`` exits 0 and lists its options; a command that takes a model has
``-m/--model``, one that writes outputs ``-o/--out``, one that reads params ``--params``,
one with a progress bar ``-q/--quiet``; an option is spelled one way everywhere. The errors
the convention promises are checked on files the tests make. A command not yet converted is
an expected failure naming the file to change (strict: fixing it turns the mark red).
"""

from __future__ import annotations

from pathlib import Path

import click
import pytest
import typer.main

from negobs.cli import app, main
from negobs.cli.options import PARAMS_FILE
from negobs.core import errors
from negobs.core.errors import EXIT_INPUT, EXIT_USAGE
from negobs.core.params import DEFAULT_PARAMS
from negobs.deploy.camera.mount import FLAGS as MOUNT_FLAGS

#: Every command (its words after ``negobs``) -> what it takes: model, out, params, quiet.
SPECS: dict[str, set[str]] = {
    "": set(),
    "ingest": {"out", "params", "quiet"},
    "split": {"out", "params"},
    "stats": {"out", "params"},
    "train": {"model", "out", "params", "quiet"},
    "evaluate": {"model", "out", "params"},
    "compare": {"out"},
    "export": {"out", "params"},
    "quantize": {"out", "params"},  # the model is its MODEL argument
    "detect": {"model", "out"},
    "bench": {"out", "params"},  # the models are its MODELS argument
    "incline": {"params"},  # prints; --json/--png also write the result
    "edge": {"params"},
    "add": set(),  # reads <--root>/params.yaml: the project it adds to
    "summary": set(),
    "synth": set(),
    "synth photos": {"out", "params"},
    "synth rgbd": {"out", "params"},
    "synth geometry": {"out", "params"},
    "synth ride": {"out", "params"},
    "labels": set(),
    "labels validate": {"params"},
    "labels convert": {"out", "params"},
    "labels build": {"out", "params"},
    "localize": {"model", "params"},  # one frame: --json (and --image) write the result
    "localize evaluate": {"model", "out", "params"},
    "localize reproduce": {"params"},
    "geometry": set(),
    "geometry evaluate": {"out", "params"},
    "geometry reproduce": set(),
    "ride": set(),  # its options are the hidden `run`'s (shown by `negobs ride --help`)
    "ride run": {"model", "out", "params", "quiet"},
    "ride evaluate": {"model", "out", "params"},
    "release": set(),
    "release create": set(),  # reads <--root>/params.yaml
    "release verify": set(),
    "release diff": set(),
}

#: What each requirement means: the option's declarations (long first).
FLAGS: dict[str, tuple[str, ...]] = {"model": ("--model", "-m"), "out": ("--out", "-o"),
                                     "params": ("--params",), "quiet": ("--quiet", "-q")}

#: (command, requirement) not met yet -> the change that meets it (files of other owners).
PENDING: dict[tuple[str, str], str] = {
}

#: Other names of one concept: never a visible option (a hidden deprecated alias may be).
SYNONYMS: dict[str, str] = {"--no-progress": "--quiet", "--silent": "--quiet",
                            "--output": "--out", "--output-dir": "--out",
                            "--params-file": "--params", "--config": "--params",
                            "--model-path": "--model", "--weights-file": "--model",
                            "--mount-tilt": "--tilt", "--height-m": "--camera-height"}

#: Options whose value is a path or number everywhere except where noted (flag vs value).
TAKES_VALUE = {"--json", "--out", "--model", "--params", "--labels", "--images", "--classes"}


def _walk(cmd: click.Command, words: tuple[str, ...] = ()):
    yield " ".join(words), cmd
    for name, sub in sorted(getattr(cmd, "commands", {}).items()):
        yield from _walk(sub, (*words, name))


COMMANDS = dict(_walk(typer.main.get_command(app)))
DOC = Path(__file__).resolve().parents[1] / "docs" / "cli.md"


def _options(cmd: click.Command) -> list[click.Option]:
    """The command's options (typer ships its own click: compared by kind, not class)."""
    return [p for p in cmd.params if p.param_type_name == "option"]


def _case(name: str, what: str):
    reason = PENDING.get((what, name) if what == "spelling" else (name, what))
    marks = [pytest.mark.xfail(reason=reason, strict=True)] if reason else []
    return pytest.param(name, what, marks=marks, id=f"{name or 'negobs'}:{what}")


def test_every_command_is_classified() -> None:
    assert set(COMMANDS) == set(SPECS), (
        f"new commands to classify in SPECS: {sorted(set(COMMANDS) - set(SPECS))}; "
        f"gone: {sorted(set(SPECS) - set(COMMANDS))}")
    assert DEFAULT_PARAMS == PARAMS_FILE  # one default params file


@pytest.mark.parametrize("name", sorted(SPECS), ids=lambda n: n or "negobs")
def test_help_exits_0_and_lists_every_option(name: str, capsys) -> None:
    cmd = COMMANDS[name]
    assert main([*name.split(), "--help"]) == 0
    out = capsys.readouterr().out
    shown = [o for o in _options(cmd) if not o.hidden]
    missing = [o.opts[0] for o in shown if o.opts[0] not in out]
    assert not missing, f"`negobs {name} --help` does not list {missing}"
    assert not shown or "Options" in out


@pytest.mark.parametrize(("name", "what"), [_case(n, w) for n, s in sorted(SPECS.items())
                                            for w in sorted(s)])
def test_command_has_the_conventional_flag(name: str, what: str) -> None:
    decls = [set(o.opts) for o in _options(COMMANDS[name])]
    assert set(FLAGS[what]) in decls, f"`negobs {name}` lacks {'/'.join(FLAGS[what])}"


def _spelling_problems(name: str) -> list[str]:
    canonical = {flags[0]: set(flags) for flags in FLAGS.values()}
    problems = []
    for opt in _options(COMMANDS[name]):
        if opt.hidden:
            continue
        names = set(opt.opts) | set(opt.secondary_opts)
        for long_name, want in canonical.items():
            if (long_name in names or (want - {long_name}) & names) and set(opt.opts) != want:
                problems.append(f"{'/'.join(opt.opts)} should be {'/'.join(sorted(want))}")
        problems += [f"{n} is {SYNONYMS[n]}'s other name" for n in names if n in SYNONYMS]
        if set(opt.opts) & TAKES_VALUE and opt.is_flag:
            problems.append(f"{'/'.join(opt.opts)} is a flag here, a value elsewhere")
    return problems


@pytest.mark.parametrize(("name", "what"), [_case(n, "spelling") for n in sorted(SPECS)])
def test_each_option_has_one_spelling(name: str, what: str) -> None:
    problems = _spelling_problems(name)
    assert not problems, f"`negobs {name}`: {problems}"


def test_a_short_flag_means_one_option_everywhere() -> None:
    seen: dict[str, set[str]] = {}
    for cmd in COMMANDS.values():
        for opt in _options(cmd):
            longs = [o for o in opt.opts if o.startswith("--")]
            for short in (o for o in opt.opts if not o.startswith("--")):
                seen.setdefault(short, set()).update(longs[:1])
    assert {s: ls for s, ls in seen.items() if len(ls) > 1} == {}


def test_no_two_names_differ_only_in_punctuation() -> None:
    names = {o for cmd in COMMANDS.values() for opt in _options(cmd)
             for o in opt.opts + opt.secondary_opts if o.startswith("--")}
    by_key: dict[str, set[str]] = {}
    for n in names:
        by_key.setdefault(n.replace("-", "").replace("_", "").lower(), set()).add(n)
    assert {k: v for k, v in by_key.items() if len(v) > 1} == {}


def test_a_command_with_a_mount_takes_all_three_mount_flags() -> None:
    partial = {}
    for name, cmd in COMMANDS.items():
        have = {o for opt in _options(cmd) for o in opt.opts} & set(MOUNT_FLAGS)
        if have and have != set(MOUNT_FLAGS):
            partial[name] = sorted(have)
    assert partial == {}


def test_docs_cli_lists_every_command_and_exit_code() -> None:
    text = DOC.read_text(encoding="utf-8")
    commands = [n for n, c in COMMANDS.items() if n and not getattr(c, "commands", None)
                and n != "ride run"]
    assert [n for n in commands if f"`negobs {n}`" not in text] == []
    codes = {v for k, v in vars(errors).items() if k.startswith("EXIT_")}
    assert [c for c in sorted(codes) if f"| {c} |" not in text] == []


@pytest.mark.parametrize("args", [
    ["detect", "x.jpg", "-m"], ["bench"], ["quantize"], ["localize", "--json", "o.json", "-m"],
    ["localize", "evaluate", "scenes", "-m"],
    ["ride", "frames", "--model"],
], ids=lambda a: " ".join(a[:2]))
def test_a_folder_given_as_a_model_is_named(args: list[str], tmp_path: Path, capsys) -> None:
    folder = tmp_path / "export"
    folder.mkdir()
    assert main([*args, str(folder)]) == EXIT_USAGE
    err = " ".join(capsys.readouterr().err.replace("│", " ").split())  # unwrap click's box
    assert f"{folder} is a folder, expected a .onnx file" in err


def test_a_missing_params_file_names_the_file_and_the_flag(tmp_path: Path, monkeypatch,
                                                           capsys) -> None:
    monkeypatch.chdir(tmp_path)  # outside the project: no params.yaml here
    assert main(["synth", "rgbd", "-o", "scenes"]) == EXIT_INPUT
    err = capsys.readouterr().err
    assert f"looked for {tmp_path.resolve() / 'params.yaml'}" in err and "--params" in err
    assert "Traceback" not in err and not (tmp_path / "scenes").exists()
    # a command that runs on the built-in defaults still refuses a named file that is absent
    (tmp_path / "labels").mkdir()
    assert main(["labels", "validate", "labels", "--images", "labels",
                 "--params", "mine.yaml"]) == EXIT_INPUT
    assert f"looked for {tmp_path.resolve() / 'mine.yaml'}" in capsys.readouterr().err


def test_a_broken_params_file_gives_the_real_error(tmp_path: Path, capsys) -> None:
    bad = tmp_path / "params.yaml"
    bad.write_text("localize:\n  window_px: [5\n", encoding="utf-8")
    assert main(["localize", "reproduce", "--params", str(bad)]) == EXIT_INPUT
    err = capsys.readouterr().err
    assert f"{bad}: line 3: not valid YAML" in err and "<unicode string>" not in err
    bad.write_text("localize:\n  window_px: wide\n", encoding="utf-8")
    assert main(["localize", "reproduce", "--params", str(bad)]) == EXIT_INPUT
    assert f"{bad}: field 'localize.window_px'" in capsys.readouterr().err


#: A pipeline command, the bad params.yaml value it is given, the dotted path its error names
BAD_FIELDS = [
    (["export", "best.pt"], "export:\n  conf_threshold: 2\n", "export.conf_threshold"),
    (["evaluate", "--checkpoint", "best.pt"], "evaluate:\n  nms_iou: wide\n", "evaluate.nms_iou"),
    (["train", "--model", "tinyyolo"], "train:\n  families:\n    cpu:\n      batch_size: 0\n",
     "train.families.cpu.batch_size"),
    (["train", "--model", "tinyyolo"],
     "train:\n  families:\n    cpu:\n      models:\n        tinyyolo:\n          lr: fast\n",
     "train.families.cpu.models.tinyyolo.lr"),
    (["labels", "build"], "labels:\n  classes: []\n", "labels.classes"),
    (["stats"], "stats:\n  truth: 3\n", "stats.truth"),
    (["split"], "split:\n  val_fraction: 2\n", "split.val_fraction"),
    (["split"], "ingest:\n  near_duplicate_phash: many\n", "ingest.near_duplicate_phash"),
    (["ingest", "photos", "--out", "data"], "ingest:\n  size: big\n", "ingest.size"),
    (["synth", "photos", "--out", "photos"], "synth:\n  count: 0\n", "synth.count"),
    (["synth", "ride"], "ride:\n  synth:\n    segments: [wall]\n", "ride.synth.segments"),
]


@pytest.mark.parametrize(("args", "text", "field"), BAD_FIELDS,
                         ids=[f"{a[0]}-{f}" for a, _, f in BAD_FIELDS])
def test_a_bad_params_value_names_its_dotted_path(args: list[str], text: str, field: str,
                                                  tmp_path: Path, monkeypatch, capsys) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "params.yaml").write_text(text, encoding="utf-8")
    assert main([*args, "--params", "params.yaml"]) == EXIT_INPUT
    err = capsys.readouterr().err
    assert f"field '{field}'" in err and "Traceback" not in err


def test_add_reads_the_projects_release_section(tmp_path: Path, capsys) -> None:
    (tmp_path / "params.yaml").write_text("release:\n  max_file_mb: -1\n", encoding="utf-8")
    (tmp_path / "p.jpg").write_bytes(b"")
    assert main(["add", str(tmp_path / "p.jpg"), "--contributor", "A", "--licence", "CC0-1.0",
                 "--root", str(tmp_path), "--no-repro"]) == EXIT_INPUT
    assert "field 'release.max_file_mb'" in capsys.readouterr().err
