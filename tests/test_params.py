"""One config pattern: typed sections, every bad value refused with its dotted path (exit 3)."""

from __future__ import annotations

import ast
import dataclasses
import typing
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from negobs.cli import main
from negobs.cli.params import Params, project_params
from negobs.core.errors import EXIT_INPUT, InputError
from negobs.core.params import between, build, load_params
from negobs.deploy.localize.config import LocalizeConfig

REPO = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class Inner:
    size: tuple[float, float] = (1.0, 2.0)
    n: int = between(3, lo=1)


@dataclass(frozen=True)
class Outer:
    inner: Inner = field(default_factory=Inner)
    fraction: float = between(0.5, lo=0.0, hi=1.0)
    name: str | None = None
    ok: bool = True


@pytest.mark.parametrize(("data", "where", "what"), [
    ({"extra": 1}, "s.extra", "unknown key"),
    ({"fraction": "0.3"}, "s.fraction", "must be a number"),
    ({"fraction": 1.5}, "s.fraction", "in [0.0, 1.0]"),
    ({"ok": "yes"}, "s.ok", "true or false"),
    ({"inner": {"n": 0}}, "s.inner.n", "in [1"),
    ({"inner": {"n": 2.5}}, "s.inner.n", "an integer"),
    ({"inner": {"size": [1.0]}}, "s.inner.size", "a list of 2"),
    ({"inner": {"bogus": 1}}, "s.inner.bogus", "unknown key"),
    ({"inner": 3}, "s.inner", "a mapping"),
])
def test_build_refuses_with_the_dotted_path(data, where, what) -> None:
    with pytest.raises(InputError) as info:
        build(Outer, data, "s", path="p.yaml")
    assert info.value.field == where and what in info.value.message
    assert info.value.exit_code == EXIT_INPUT and str(info.value).startswith("p.yaml")


def test_build_converts_and_keeps_defaults() -> None:
    got = build(Outer, {"fraction": 1, "inner": {"size": [3, 4]}, "name": None}, "s")
    assert got == Outer(Inner((3.0, 4.0), 3), 1.0, None, True)
    assert isinstance(got.fraction, float)


def test_missing_params_file_is_an_error_unless_a_deployed_command(tmp_path,
                                                                   monkeypatch) -> None:
    with pytest.raises(InputError, match="no params file"):
        project_params(tmp_path / "params.yaml")
    with pytest.raises(InputError, match="no params file"):  # a named file must exist
        project_params(tmp_path / "params.yaml", deployed=True)
    monkeypatch.chdir(tmp_path)  # the chair: no project, the implicit params.yaml absent
    assert project_params(Path("params.yaml"), deployed=True) == Params()


def test_the_project_params_file_is_one_valid_tree() -> None:
    """Every section of params.yaml is a field of the tree and the other way round."""
    tree = project_params(REPO / "params.yaml")
    assert set(load_params(REPO / "params.yaml")) == {f.name for f in dataclasses.fields(Params)}
    assert tree.localize.conf_threshold == 0.60 and tree.hazards.cell_m > 0


def test_geometry_string_value_is_exit_3_naming_the_key(tmp_path, capsys) -> None:
    bad = tmp_path / "p.yaml"
    bad.write_text("geometry:\n  cloud:\n    voxel_m: 'fine'\n")
    depth = tmp_path / "d.npy"
    depth.write_bytes(b"")
    rc = main(["incline", str(depth), "--intrinsics", str(tmp_path / "k.json"), "--pitch", "30",
               "--params", str(bad)])
    err = capsys.readouterr().err
    assert rc == EXIT_INPUT and "geometry.cloud.voxel_m" in err and "number" in err
    assert str(bad) in err


def test_named_params_file_must_exist(tmp_path, capsys) -> None:
    rc = main(["incline", str(tmp_path / "d.npy"), "--params", str(tmp_path / "nope.yaml")])
    assert rc == EXIT_INPUT and "no params file" in capsys.readouterr().err


def test_localize_refuses_unknown_keys_and_cross_field_values(tmp_path) -> None:
    with pytest.raises(InputError) as info:
        build(LocalizeConfig, {"window_pix": 5}, "localize")
    assert info.value.field == "localize.window_pix"
    bad = tmp_path / "p.yaml"
    bad.write_text("localize:\n  window_px: 2\n  min_valid_px: 5\n")
    with pytest.raises(InputError) as info:  # a __post_init__ check: field and file named
        project_params(bad)
    assert info.value.field == "localize.min_valid_px" and info.value.path == str(bad)
    tree = build(Params, {"localize": {"synth": {"count": 3}}}, "")
    assert tree.localize.synth.count == 3 and isinstance(tree.localize, LocalizeConfig)


def _params_file(folder, text: str, name: str = "p.yaml"):
    path = folder / name
    path.write_text(text)
    return path


def _assert_refused(capsys, argv: list[str], where: str, what: str) -> None:
    """``negobs ARGV`` exits 3 naming the dotted key ``where`` and saying ``what``."""
    rc = main(argv)
    err = capsys.readouterr().err
    assert rc == EXIT_INPUT and f"'{where}'" in err and what in err, err


@pytest.mark.parametrize(("yaml_text", "where", "what"), [
    ("split:\n  val_fraction: '0.1'\n", "split.val_fraction", "a number"),
    ("split:\n  test_fraction: 1.5\n", "split.test_fraction", "in [0.0, 1.0]"),
    ("split:\n  scene_check: {method: sift}\n", "split.scene_check.method", "one of"),
    ("split:\n  scene_check: {features: 4}\n", "split.scene_check.features", "in [8"),
    ("split:\n  scene_check: {bogus: 1}\n", "split.scene_check.bogus", "unknown key"),
    ("ingest:\n  near_duplicate_phash: 2.5\n", "ingest.near_duplicate_phash", "integer"),
])
def test_split_bad_param_is_exit_3_naming_the_key(tmp_path, capsys, yaml_text, where,
                                                  what) -> None:
    bad = _params_file(tmp_path, yaml_text)
    _assert_refused(capsys, ["split", "--params", str(bad), "--manifest",
                             str(tmp_path / "none.csv")], where, what)


@pytest.mark.parametrize(("yaml_text", "where", "what"), [
    ("ingest:\n  size: '412'\n", "ingest.size", "an integer"),
    ("ingest:\n  jpeg_quality: 101\n", "ingest.jpeg_quality", "in [1, 100]"),
    ("ingest:\n  side: diagonal\n", "ingest.side", "one of"),
    ("ingest:\n  upscale: 'no'\n", "ingest.upscale", "true or false"),
    ("ingest:\n  max_decode_mb: 0\n", "ingest.max_decode_mb", "> 0"),
    ("ingest:\n  colour: 1\n", "ingest.colour", "unknown key"),
])
def test_ingest_bad_param_is_exit_3_naming_the_key(tmp_path, capsys, yaml_text, where,
                                                   what) -> None:
    bad = _params_file(tmp_path, yaml_text)
    (tmp_path / "src").mkdir()
    _assert_refused(capsys, ["ingest", str(tmp_path / "src"), "--out", str(tmp_path / "out"),
                             "--params", str(bad)], where, what)
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(("yaml_text", "where", "what"), [
    ("release:\n  max_file_mb: '50'\n", "release.max_file_mb", "a number"),
    ("release:\n  max_batch_files: 0\n", "release.max_batch_files", "in [1"),
    ("release:\n  max_compression_ratio: 0\n", "release.max_compression_ratio", "> 0"),
    ("release:\n  keep_icc: 1\n", "release.keep_icc", "true or false"),
    ("release:\n  repro_target: [stats]\n", "release.repro_target", "a string"),
    ("release:\n  max_files: 5\n", "release.max_files", "unknown key"),
    ("ingest:\n  interpolation: cubic\n", "ingest.interpolation", "one of"),
])
def test_add_bad_param_is_exit_3_naming_the_key(tmp_path, capsys, yaml_text, where,
                                                what) -> None:
    root, photos = tmp_path / "project", tmp_path / "photos"
    root.mkdir()
    photos.mkdir()
    _params_file(root, yaml_text, "params.yaml")
    _assert_refused(capsys, ["add", str(photos), "--contributor", "A", "--licence", "CC0-1.0",
                             "--root", str(root), "--no-repro"], where, what)
    assert not (root / "data" / "raw").exists()


_FAMILY = "train:\n  families:\n    cpu:\n"
_MODEL = _FAMILY + "      models:\n        resnet:\n"


@pytest.mark.parametrize(("yaml_text", "where", "what"), [
    ("train:\n  family: 3\n", "train.family", "a string"),
    (_FAMILY + "      batch_size: '8'\n", "train.families.cpu.batch_size", "an integer"),
    (_FAMILY + "      lr: -0.1\n", "train.families.cpu.lr", "in [0.0"),
    (_FAMILY + "      optimizer: adam\n", "train.families.cpu.optimizer", "one of"),
    (_FAMILY + "      augment: {flip: 1.5}\n", "train.families.cpu.augment.flip", "in [0.0"),
    (_FAMILY + "      augment: {flipp: 0.5}\n", "train.families.cpu.augment.flipp",
     "unknown key"),
    (_FAMILY + "      loss: {box_gain: x}\n", "train.families.cpu.loss.box_gain", "a number"),
    (_FAMILY + "      epoch: 3\n", "train.families.cpu.epoch", "unknown key"),
    (_MODEL + "          time_budget_minutes: 'soon'\n",
     "train.families.cpu.models.resnet.time_budget_minutes", "a number"),
    (_MODEL + "          arch: 3\n", "train.families.cpu.models.resnet.arch", "a mapping"),
    (_FAMILY + "      models: {resnet50: {}}\n", "train.families.cpu.models.resnet50",
     "one of"),
    ("seed: 1.5\n", "seed", "an integer"),
])
def test_train_bad_param_is_exit_3_naming_the_key(tmp_path, capsys, yaml_text, where,
                                                  what) -> None:
    bad = _params_file(tmp_path, yaml_text)
    _assert_refused(capsys, ["train", "--model", "resnet", "--params", str(bad), "--data-root",
                             str(tmp_path), "--out", str(tmp_path / "out"), "--no-progress"],
                    where, what)
    assert not (tmp_path / "out").exists()


def test_build_checks_keys_and_values_of_typed_mappings() -> None:
    @dataclass(frozen=True)
    class Holder:
        inners: dict[str, Inner] = field(default_factory=dict)

    got = build(Holder, {"inners": {"a": {"n": 2}}}, "h")
    assert got.inners == {"a": Inner(n=2)}
    with pytest.raises(InputError) as info:
        build(Holder, {"inners": {"a": {"n": 0}}}, "h")
    assert info.value.field == "h.inners.a.n"


def _raw_mappings(cls: type, where: str) -> list[str]:
    """Fields of the tree typed as a free-form mapping (``dict``, ``dict[str, Any]``, ``Any``):
    values that would reach code unchecked."""
    out = []
    for f in dataclasses.fields(cls):
        hint = typing.get_type_hints(cls)[f.name]
        args = [a for a in typing.get_args(hint) if a is not type(None)] or [hint]
        for a in args:
            if a is typing.Any or a is dict or (typing.get_origin(a) is dict
                                                 and typing.Any in typing.get_args(a)):
                out.append(f"{where}{f.name}")
            elif dataclasses.is_dataclass(a):
                out += _raw_mappings(a, f"{where}{f.name}.")
            elif typing.get_origin(a) is dict and dataclasses.is_dataclass(typing.get_args(a)[1]):
                out += _raw_mappings(typing.get_args(a)[1], f"{where}{f.name}.*.")
    return out


#: The one free-form mapping left: a model entry's ``arch``, the architecture's own keyword
#: arguments (tinyyolo: width; resnet: block, layers, width; densenet: growth_rate, ...;
#: darknet: cfg), passed to the model's builder, which checks them when training starts.
RAW_ALLOWED = {"train.families.models.arch"}


def test_every_params_value_is_typed() -> None:
    """No section or sub-section of the tree is a raw mapping (but ``RAW_ALLOWED``)."""
    assert set(_raw_mappings(Params, "")) <= RAW_ALLOWED


#: What may read a params file: the CLI's tree loader and the loader itself.
READERS = {"load_params", "project_params", "wants_defaults", "section", "section_params"}


def test_no_library_reads_the_params_file() -> None:
    """Only ``negobs.cli`` reads params.yaml: libraries take their typed section."""
    found = []
    for path in sorted((REPO / "src" / "negobs").rglob("*.py")):
        rel = path.relative_to(REPO / "src")
        if rel.parts[1] == "cli" or rel.as_posix() == "negobs/core/params.py":
            continue
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom) and node.module in (
                    "negobs.core.params", "negobs.cli.params"):
                found += [f"{rel}:{node.lineno}: imports {a.name}" for a in node.names
                          if a.name in READERS]
    assert found == [], found
