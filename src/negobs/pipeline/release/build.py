"""``negobs release VERSION``: a versioned, checksummed, byte-reproducible dataset release."""

from __future__ import annotations

import csv
import datetime as dt
import hashlib
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

from negobs.core.errors import RefusedError
from negobs.core.io import (
    atomic_dir,
    atomic_write_bytes,
    atomic_write_text,
    new_token,
    sha256_file,
)
from negobs.labels.coco import with_provenance
from negobs.pipeline.release.archive import build_archive, read_members
from negobs.pipeline.release.config import ReleaseInputs
from negobs.pipeline.release.contents import (
    CHECKSUMS,
    MANIFEST,
    ReleaseDiff,
    checksums_text,
    diff_releases,
    manifest_text,
    parse_manifest,
)
from negobs.pipeline.release.datasheet import (
    SPLITS,
    SheetFacts,
    datasheet,
    formats,
    resize_rule,
    split_targets,
    split_warnings,
)
from negobs.pipeline.release.dvc import dvc_bin
from negobs.pipeline.release.names import licence_url, project_licence
from negobs.pipeline.release.version import Version, parse_version

#: ``releases/current/``: the newest release under a path without its version.
CURRENT = "current"
TAG_PREFIX = "dataset-v"


def archive_name(version: str) -> str:
    """File name of a release's archive."""
    return f"negobs-dataset-{version}.tar.gz"


# --------------------------------------------------------------------------- project state


def _git(root: Path, *args: str, check: bool = True) -> subprocess.CompletedProcess:
    return subprocess.run(
        ["git", *args], cwd=root, capture_output=True, text=True, check=check
    )


def existing_versions(releases_dir: Path) -> list[Version]:
    """Versions already released under ``releases_dir``, oldest first."""
    out = set()
    if releases_dir.is_dir():
        for p in releases_dir.iterdir():
            name = p.name[:-4] if p.name.endswith(".dvc") else p.name
            if (p.is_dir() or p.name.endswith(".dvc")) and not p.name.startswith("."):
                try:
                    out.add(parse_version(name))
                except Exception:
                    continue
    return sorted(out)


def check_validation_clean(root: Path) -> None:
    """Refuse unless ``labels/report.json`` exists and holds no error."""
    report_path = root / "labels" / "report.json"
    if not report_path.exists():
        raise RefusedError(
            "no label validation report: run `dvc repro` (the labels stage) first",
            path=report_path,
        )
    try:
        report = json.loads(report_path.read_text())
    except ValueError:
        raise RefusedError("label validation report is not JSON", path=report_path) from None
    errors = [p for p in report.get("problems", []) if p.get("severity") == "error"]
    if errors:
        first = errors[0]
        raise RefusedError(
            f"label validation is not clean: {len(errors)} error(s), first: "
            f"{first.get('file')}: {first.get('message')}",
            path=report_path,
        )


def check_dvc_committed(root: Path, target: str | None = None) -> None:
    """Refuse unless the data is committed to DVC: ``dvc status`` of ``target`` (a stage)
    and everything upstream of it (the raw batches included) is clean; all stages if None.

    A dataset release needs the curation stages (``release.repro_target``, default
    ``stats``), not trained models.
    """
    args = [target, "--with-deps"] if target else []
    proc = subprocess.run(
        [dvc_bin(), "status", *args, "--json"], cwd=root, capture_output=True, text=True,
        env={**os.environ, "DVC_NO_ANALYTICS": "1"},
    )
    if proc.returncode != 0:
        raise RefusedError(f"`dvc status` failed: {proc.stderr.strip()[:300]}", path=root)
    try:
        status = json.loads(proc.stdout or "{}")
    except ValueError:
        status = {"?": proc.stdout[:200]}
    if status:
        stages = ", ".join(sorted(status)[:5])
        raise RefusedError(
            f"the data is not committed to DVC (changed: {stages}): run `dvc repro` "
            "(or `dvc commit`) and commit dvc.lock to git first",
            path=root / "dvc.lock",
        )
    dirty = _git(root, "status", "--porcelain", "--", "dvc.lock", "dvc.yaml", "params.yaml",
                 "data/raw", check=False).stdout.strip()
    if dirty:
        raise RefusedError(
            "dvc.lock / dvc.yaml / params.yaml / data/raw/*.dvc have uncommitted changes: "
            "commit them to git first",
            path=root / "dvc.lock",
        )


def check_remote(root: Path, remote: str | None) -> None:
    """Refuse before building anything when there is no DVC remote to push to; warn (stderr)
    when the remote is a local path, which a clone elsewhere cannot fetch from."""
    proc = subprocess.run([dvc_bin(), "remote", "list"], cwd=root, capture_output=True,
                          text=True, env={**os.environ, "DVC_NO_ANALYTICS": "1"})
    urls = {f[0]: (f[1] if len(f) > 1 else "")  # "name  url  (default)"
            for f in (ln.split() for ln in proc.stdout.splitlines()) if f}
    if proc.returncode != 0 or not urls or (remote and remote not in urls):
        want = f"remote '{remote}'" if remote else "a DVC remote"
        raise RefusedError(f"no {want} configured: `dvc remote add -d NAME PATH_OR_URL` "
                           "(or --no-push)", path=root / ".dvc/config")
    if not remote:
        remote = subprocess.run([dvc_bin(), "remote", "default"], cwd=root,
                                capture_output=True, text=True).stdout.strip()
        if not remote:
            raise RefusedError("no default DVC remote: `dvc remote default NAME` or --remote",
                               path=root / ".dvc/config")
    url = urls.get(remote, "")
    if "://" not in url:
        print(f"warning: the DVC remote '{remote}' is a local path ({url}): a clone on another "
              "machine cannot fetch this release without `--remote-config url=...` "
              "(docs/release.md, \"The DVC remote\")", file=sys.stderr)


def source_date(root: Path) -> dt.datetime:
    """Release date: ``SOURCE_DATE_EPOCH`` if set, else the time of the last git commit."""
    epoch = os.environ.get("SOURCE_DATE_EPOCH")
    if epoch is None:
        proc = _git(root, "log", "-1", "--format=%ct", check=False)
        epoch = proc.stdout.strip() or "0"
    return dt.datetime.fromtimestamp(int(epoch), tz=dt.timezone.utc)


# --------------------------------------------------------------------------- reading the data


def _read_lines(path: Path) -> list[str]:
    if not path.exists():
        raise RefusedError("missing: run `dvc repro` first", path=path)
    return [ln.strip() for ln in path.read_text().splitlines() if ln.strip()]


def _data_manifest(root: Path) -> dict[str, dict[str, str]]:
    path = root / "data" / "manifest.csv"
    if not path.exists():
        raise RefusedError("missing data manifest: run `dvc repro` first", path=path)
    with open(path, newline="") as fh:
        return {row["id"]: row for row in csv.DictReader(fh) if row.get("id")}


def _first(row: dict[str, str], *names: str) -> str:
    for n in names:
        if row.get(n):
            return row[n]
    return ""


def _batch_info(root: Path, src: dict[str, str], cache: dict[str, dict]
                ) -> tuple[str, str, str]:
    """``(batch, date added, "lat,lon")`` of a photo from its ``negobs add`` batch record.

    The location is given only when the batch was added with ``--keep-location``.
    """
    if Path(src.get("source_root", "")).name != "raw" or "/" not in src.get("source_path", ""):
        return "", "", ""
    batch, name = src["source_path"].split("/", 1)
    if batch not in cache:
        path = root / src["source_root"] / batch / "batch.json"
        try:
            cache[batch] = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            cache[batch] = {}
    record = cache[batch]
    location = ""
    if record.get("keep_location") is True:
        for f in record.get("files", []):
            loc = f.get("location")
            if f.get("name") == name and isinstance(loc, dict):
                location = f"{loc.get('lat')},{loc.get('lon')}"
    return batch, str(record.get("date", "")), location


def _origin(root: Path, src: dict[str, str], batch: str) -> str:
    """``contributed`` (a `negobs add` batch), ``synthetic`` (a folder written by
    `negobs synth photos`, which holds its scenes.json) or ``unknown``."""
    if batch:
        return "contributed"
    folder = src.get("source_root", "")
    if folder and (root / folder / "scenes.json").is_file():
        return "synthetic"
    return "unknown"


def _contributor(src: dict[str, str], origin: str) -> str:
    who = _first(src, "contributor")
    return "negobs-synth" if origin == "synthetic" and who in ("", "unknown") else who


def _licence(src: dict[str, str], origin: str) -> str:
    """The image's licence; negobs generated a synthetic one: the project's licence."""
    licence = _first(src, "licence", "license") or "unknown"
    return project_licence() if origin == "synthetic" and licence == "unknown" else licence


def collect_files(root: Path) -> tuple[dict[str, bytes | Path], list[dict[str, str]]]:
    """Every file of the release (relative path -> bytes or source path) and manifest rows."""
    files: dict[str, bytes | Path] = {}
    rows: list[dict[str, str]] = []
    manifest = _data_manifest(root)
    batches: dict[str, dict] = {}
    classes = root / "labels" / "classes.txt"
    if not classes.exists():
        raise RefusedError("missing class list: run `dvc repro` first", path=classes)
    files["classes.txt"] = classes
    names = [ln.strip() for ln in classes.read_text().splitlines() if ln.strip()]
    present = [s for s in SPLITS
               if s != "test" or (root / "data" / "splits" / "test.txt").exists()]
    for split in present:
        listed = _read_lines(root / "data" / "splits" / f"{split}.txt")
        rel_paths = []
        for line in listed:
            image = root / line
            image_id = Path(line).stem
            label = root / "labels" / "yolo" / f"{image_id}.txt"
            voc = root / "labels" / "voc" / f"{image_id}.xml"
            if not image.exists():
                raise RefusedError(f"listed in the {split} split but missing", path=image)
            label_bytes = label.read_bytes() if label.exists() else b""
            rel_image = f"images/{split}/{image.name}"
            files[rel_image] = image
            files[f"labels/{split}/{image_id}.txt"] = label_bytes
            if voc.exists():
                files[f"voc/{image_id}.xml"] = voc
            rel_paths.append(rel_image)
            src = manifest.get(image_id, {})
            batch, added, location = _batch_info(root, src, batches)
            origin = _origin(root, src, batch)
            rows.append(
                {
                    "id": image_id,
                    "split": split,
                    "image": rel_image,
                    "image_sha256": hashlib.sha256(image.read_bytes()).hexdigest(),
                    "label_sha256": hashlib.sha256(label_bytes).hexdigest(),
                    "boxes": str(sum(1 for ln in label_bytes.decode().splitlines() if ln.strip())),
                    "source_sha256": _first(src, "source_sha256"),
                    "contributor": _contributor(src, origin),
                    "licence": _licence(src, origin),
                    "capture_time": _first(src, "capture_time"),
                    "duplicate_group": _first(src, "duplicate_group", "group"),
                    "batch": batch,
                    "added": added,
                    "location": location,
                    "origin": origin,
                }
            )
        files[f"splits/{split}.txt"] = ("\n".join(sorted(rel_paths)) + "\n").encode()
        coco = root / "data" / "splits" / f"{split}.coco.json"
        if coco.exists():
            files[f"coco/{split}.json"] = coco
    stats_dir = root / "eval" / "dataset"
    if stats_dir.is_dir():
        for p in sorted(stats_dir.rglob("*")):
            if p.is_file() and not p.is_symlink():
                files[f"stats/{p.relative_to(stats_dir).as_posix()}"] = p
    yaml_lines = [
        "# Ultralytics dataset file: paths are relative to this file's folder",
        "train: images/train",
        "val: images/val",
        *(["test: images/test"] if "test" in present else []),
        "names:",
        *[f"  {i}: {n}" for i, n in enumerate(names)],
    ]
    files["dataset.yaml"] = ("\n".join(yaml_lines) + "\n").encode()
    files[MANIFEST] = manifest_text(rows).encode()
    return files, rows


# --------------------------------------------------------------------------- datasheet, COCO


def sheet_facts(params: ReleaseInputs, version: str, date: dt.datetime, previous: str | None,
                commit: str, files: dict[str, bytes | Path]) -> SheetFacts:
    """What the datasheet states besides the rows, from the project's files and params."""
    classes = files["classes.txt"]
    text = classes.read_text() if isinstance(classes, Path) else classes.decode()
    return SheetFacts(version, date, previous, commit,
                      [ln.strip() for ln in text.splitlines() if ln.strip()],
                      split_targets(params.split), resize_rule(params.ingest), formats(files))


def release_coco(files: dict[str, bytes | Path], rows: list[dict[str, str]],
                 facts: SheetFacts) -> None:
    """Fill ``info`` (this release) and ``licenses`` (per image) of the COCO files, in place."""
    licence_of = {Path(r["image"]).name: r["licence"] for r in rows}
    for split in SPLITS:
        rel = f"coco/{split}.json"
        if rel not in files:
            continue
        content = files[rel]
        coco = json.loads(content.read_bytes() if isinstance(content, Path) else content)
        names = {img.get("file_name") for img in coco.get("images", [])}
        who = sorted({r["contributor"] or "unknown" for r in rows
                      if Path(r["image"]).name in names})
        info = {"description": f"negobs pothole dataset {facts.version}, {split} split "
                               "(README.md: the datasheet)",
                "version": facts.version, "year": facts.date.year,
                "date_created": facts.date.date().isoformat(),
                "contributor": ", ".join(who)}
        coco = with_provenance(coco, info, licence_of, licence_url)
        files[rel] = (json.dumps(coco, indent=1) + "\n").encode()


# --------------------------------------------------------------------------- build


def _release_labels(files_or_members: dict[str, Any]) -> dict[str, str]:
    out = {}
    for rel, content in files_or_members.items():
        parts = rel.split("/")
        if len(parts) == 3 and parts[0] == "labels" and rel.endswith(".txt"):
            data = content.read_bytes() if isinstance(content, Path) else content
            out[Path(parts[2]).stem] = data.decode()
    return out


def load_release(target: Path) -> tuple[str, dict[str, bytes]]:
    """A release's files by relative path, from its folder or its archive."""
    if target.is_dir():
        files = {
            p.relative_to(target).as_posix(): p.read_bytes()
            for p in sorted(target.rglob("*"))
            if p.is_file()
        }
        return target.name, files
    members = read_members(target)
    prefix = os.path.commonprefix([m.split("/", 1)[0] + "/" for m in members]).rstrip("/")
    files = {m.split("/", 1)[1]: data for m, data in members.items() if "/" in m}
    return prefix or target.name, files


def compute_diff(old: tuple[str, dict[str, bytes]], new: tuple[str, dict[str, bytes]]
                 ) -> ReleaseDiff:
    """The changes from one loaded release to another."""
    (old_name, old_files), (new_name, new_files) = old, new
    return diff_releases(
        old_name,
        parse_manifest(old_files.get(MANIFEST, b"id\n").decode()),
        _release_labels(old_files),
        new_name,
        parse_manifest(new_files.get(MANIFEST, b"id\n").decode()),
        _release_labels(new_files),
    )


def _check_can_release(root: Path, version: Version, releases_dir: Path, tag: bool,
                       push: bool, check_dvc: bool, remote: str | None,
                       repro_target: str) -> str:
    """Refuse (exit 5) before anything is built; returns the tag name."""
    target = releases_dir / str(version)
    archive = releases_dir / archive_name(str(version))
    leftovers = [archive.with_name(archive.name + ext) for ext in (".sha256", ".dvc")]
    if target.exists() or archive.exists() or version in existing_versions(releases_dir):
        raise RefusedError(f"release {version} already exists: versions are never overwritten",
                           path=target)
    tag_name = f"{TAG_PREFIX}{version}"
    if tag and _git(root, "rev-parse", "-q", "--verify", f"refs/tags/{tag_name}",
                    check=False).returncode == 0:
        raise RefusedError(f"git tag {tag_name} already exists", path=root)
    for p in leftovers:
        if p.exists():
            raise RefusedError(f"{p.name} exists without its release {version} (left by an "
                               "interrupted run?): negobs never overwrites it; remove it",
                               path=p)
    current = releases_dir / CURRENT
    if current.exists() and not (current / "release.json").is_file():
        raise RefusedError(f"{current} was not written by negobs (no release.json): it is "
                           "never replaced; move it away", path=current)
    check_validation_clean(root)
    if check_dvc:
        check_dvc_committed(root, repro_target or None)
    if push:
        check_remote(root, remote)
    return tag_name


def _changelog(version: Version, rows: list[dict], files: dict[str, bytes | Path],
               releases_dir: Path, root: Path, previous: str | None, date: dt.datetime
               ) -> tuple[str, ReleaseDiff | None]:
    """The new CHANGELOG.md (this release's entry on top) and the diff to the previous."""
    diff = None
    old_changelog = ""
    if previous:
        if not (releases_dir / previous).is_dir():
            raise RefusedError(f"the previous release {previous} is not in the workspace (the "
                               f"CHANGELOG is computed against it): `dvc pull "
                               f"{(releases_dir / previous).relative_to(root)}.dvc` first",
                               path=releases_dir / previous)
        prev_loaded = load_release(releases_dir / previous)
        new_loaded = (str(version), {
            k: (v.read_bytes() if isinstance(v, Path) else v) for k, v in files.items()
        })
        diff = compute_diff(prev_loaded, new_loaded)
        old_changelog = prev_loaded[1].get("CHANGELOG.md", b"").decode()
    entry = f"## {version} ({date.date().isoformat()})\n\n"
    if diff is None:
        entry += f"- first release: {len(rows)} images, "
        entry += f"{sum(int(r['boxes']) for r in rows)} boxes\n"
    else:
        entry += f"Changes since {previous}:\n\n" + diff.changelog()
    body = old_changelog.split("\n", 2)[2] if old_changelog.startswith("# Changelog") else ""
    return "# Changelog\n\n" + entry + "\n" + body, diff


def _write_release(target: Path, archive: Path, files: dict[str, bytes | Path],
                   version: Version) -> str:
    """The release folder and its archive (+ ``.sha256``); returns the archive's sha256."""
    with atomic_dir(target) as tmp:
        for rel, content in files.items():
            dest = tmp / rel
            dest.parent.mkdir(parents=True, exist_ok=True)
            if isinstance(content, Path):
                shutil.copyfile(content, dest)
            else:
                dest.write_bytes(content)
        sidecar = archive.with_name(archive.name + ".sha256")
        try:
            build_archive(tmp, archive, prefix=f"negobs-dataset-{version}")
            archive_sha = sha256_file(archive)
            atomic_write_text(sidecar, f"{archive_sha}  {archive.name}\n")
        except BaseException:
            archive.unlink(missing_ok=True)
            sidecar.unlink(missing_ok=True)
            raise
    return archive_sha


def _publish_current(target: Path, version: Version) -> tuple[Path | None, Path | None]:
    """``releases/current/``: a copy (hard links) of the newest release, the version-free
    path that ``dvc import`` / ``dvc update --rev`` follow. Returns (current, the previous
    one set aside) or (None, None) when this is not the newest version."""
    releases_dir = target.parent
    if any(v > version for v in existing_versions(releases_dir)):
        return None, None
    current = releases_dir / CURRENT
    old = None
    if current.exists():
        old = releases_dir / f".{CURRENT}.previous-{new_token()}"  # a fresh name: never
        os.replace(current, old)  # an existing folder
    shutil.copytree(target, current, copy_function=_link_or_copy)
    return current, old


def _link_or_copy(src: str, dst: str) -> None:
    try:
        os.link(src, dst)
    except OSError:
        shutil.copy2(src, dst)


def _undo(paths: list[Path], current: Path | None, old_current: Path | None,
          current_dvc: bytes | None) -> None:
    """No partial release: what this run made goes (the new folder, archive, alias and
    .dvc files, none of which existed before); the previous alias and its .dvc come back."""
    for p in paths:
        if p.is_dir():
            shutil.rmtree(p, ignore_errors=True)
        else:
            p.unlink(missing_ok=True)
    if current is not None:
        shutil.rmtree(current, ignore_errors=True)
        dvc_file = current.with_name(current.name + ".dvc")
        if current_dvc is None:
            dvc_file.unlink(missing_ok=True)
        else:
            atomic_write_bytes(dvc_file, current_dvc)
        if old_current is not None:
            os.replace(old_current, current)


def _publish(root: Path, target: Path, archive: Path, version: Version, push: bool,
             remote: str | None) -> tuple[Path | None, bool]:
    """``releases/current`` and the DVC push; on failure nothing of this release is left.
    Returns (current or None, pushed)."""
    sidecar = archive.with_name(archive.name + ".sha256")
    made = [target, archive, sidecar, target.with_name(target.name + ".dvc"),
            archive.with_name(archive.name + ".dvc")]  # _check_can_release: none existed
    dvc_file = target.parent / f"{CURRENT}.dvc"
    current_dvc = dvc_file.read_bytes() if dvc_file.is_file() else None
    current, old_current = None, None
    try:
        current, old_current = _publish_current(target, version)
        pushed = push and push_release(root, target, archive, remote, current)
    except BaseException:
        _undo(made, current, old_current, current_dvc)
        raise
    if old_current is not None:
        shutil.rmtree(old_current, ignore_errors=True)
    return current, bool(pushed)


def build_release(
    version_text: str,
    root: Path = Path("."),
    *,
    releases_dir: Path | None = None,
    tag: bool = True,
    push: bool = True,
    check_dvc: bool = True,
    remote: str | None = None,
    params: ReleaseInputs | None = None,
) -> dict[str, Any]:
    """Build ``releases/<version>/`` and its archive, tag git and push the data to DVC.
    ``params``: the project's ``release:``, ``ingest:`` and ``split:`` (defaults if None)."""
    root, params = Path(root), params or ReleaseInputs()
    version = parse_version(version_text)
    releases_dir = releases_dir or root / "releases"
    target = releases_dir / str(version)
    archive = releases_dir / archive_name(str(version))
    tag_name = _check_can_release(root, version, releases_dir, tag, push, check_dvc, remote,
                                  params.release.repro_target)
    files, rows = collect_files(root)
    if not rows:
        raise RefusedError("the dataset has no images to release", path=root / "data/splits")
    older = [v for v in existing_versions(releases_dir) if v < version]
    previous = str(older[-1]) if older else None
    commit = _git(root, "rev-parse", "HEAD", check=False).stdout.strip()
    date = source_date(root)
    changelog, diff = _changelog(version, rows, files, releases_dir, root, previous, date)
    files["CHANGELOG.md"] = changelog.encode()
    facts = sheet_facts(params, str(version), date, previous, commit, files)
    for warning in split_warnings(rows, facts.targets):
        print(f"warning: release {version}: {warning}", file=sys.stderr)
    files["README.md"] = datasheet(rows, facts).encode()
    release_coco(files, rows, facts)
    files["release.json"] = (json.dumps({
        "version": str(version), "previous": previous, "commit": commit,
        "date": date.date().isoformat(), "images": len(rows),
        "boxes": sum(int(r["boxes"]) for r in rows),
        "splits": {s: sum(1 for r in rows if r["split"] == s) for s in SPLITS},
    }, indent=2) + "\n").encode()
    files[CHECKSUMS] = checksums_text(files).encode()
    archive_sha = _write_release(target, archive, files, version)
    current, pushed = _publish(root, target, archive, version, push, remote)
    if tag:
        _git(root, "tag", "-a", tag_name, "-m", f"negobs dataset release {version}")
    return {"version": str(version), "folder": str(target), "archive": str(archive),
            "archive_sha256": archive_sha, "previous": previous,
            "diff": diff.to_dict() if diff else None, "tag": tag_name if tag else None,
            "pushed": bool(pushed), "current": str(current) if current else None}


def push_release(root: Path, target: Path, archive: Path, remote: str | None,
                 current: Path | None = None) -> bool:
    """Track the release folder, archive and ``current`` alias with DVC, push them to the
    remote, and commit their ``.dvc`` files and the archive's ``.sha256`` to git."""
    env = {**os.environ, "DVC_NO_ANALYTICS": "1"}
    rels = [str(p.relative_to(root)) for p in (target, archive, current) if p is not None]
    # push everything DVC tracks (the release, the raw batches, the pipeline's outputs)
    for cmd in ([dvc_bin(), "add", *rels], [dvc_bin(), "push",
                                            *(["-r", remote] if remote else [])]):
        proc = subprocess.run(cmd, cwd=root, capture_output=True, text=True, env=env)
        if proc.returncode != 0:
            raise RefusedError(
                f"`dvc {cmd[1]}` failed: {proc.stderr.strip()[-400:]} (no release was made: "
                "check the DVC remote, then run `negobs release` again)",
                path=root,
            )
    sidecar = archive.with_name(archive.name + ".sha256")
    tracked = [r + ".dvc" for r in rels] + [str(sidecar.relative_to(root))]
    gitignore = target.parent / ".gitignore"
    if gitignore.exists():
        tracked.append(str(gitignore.relative_to(root)))
    _git(root, "add", *tracked)
    _git(root, "commit", "-q", "-m", f"dataset release {target.name}", "--", *tracked)
    return True


from negobs.pipeline.release.verify import verify_release  # noqa: E402  (re-exported)

__all__ = ["build_release", "compute_diff", "load_release", "verify_release"]
