"""Names in a crowdsourced batch: licences (SPDX), contributor slugs, batch ids."""

from __future__ import annotations

import datetime as dt
import re
import unicodedata
from importlib.metadata import PackageNotFoundError, metadata
from pathlib import Path

from negobs.core.errors import UsageError

RAW_DIR = Path("data/raw")
LABELLING_DIR = Path("data/labelling")
_BATCH_ID = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$")
_LICENSE_REF = re.compile(r"^LicenseRef-[A-Za-z0-9.-]+$")
#: Common SPDX licence ids for photos and data (https://spdx.org/licenses/);
#: anything else must be written ``LicenseRef-<name>``.
SPDX_IDS = frozenset({
    "CC0-1.0", "CC-BY-4.0", "CC-BY-SA-4.0", "CC-BY-NC-4.0", "CC-BY-NC-SA-4.0",
    "CC-BY-ND-4.0", "CC-BY-NC-ND-4.0", "CC-BY-3.0", "CC-BY-SA-3.0", "CC-BY-2.0",
    "CC-BY-SA-2.0", "CC-PDDC", "PDDL-1.0", "ODbL-1.0", "ODC-By-1.0", "CDLA-Permissive-2.0",
    "CDLA-Permissive-1.0", "CDLA-Sharing-1.0", "MIT", "Apache-2.0", "BSD-3-Clause",
    "BSD-2-Clause", "GPL-3.0-only", "GPL-3.0-or-later", "Unlicense",
})


#: Licences of :data:`SPDX_IDS` that ask for no attribution (public domain dedications).
NO_ATTRIBUTION = frozenset({"CC0-1.0", "CC-PDDC", "PDDL-1.0", "Unlicense"})
#: Licences of :data:`SPDX_IDS` whose adaptations must carry the same licence.
SHARE_ALIKE = frozenset({"ODbL-1.0", "CDLA-Sharing-1.0", "GPL-3.0-only", "GPL-3.0-or-later"})


def licence_terms(licence: str) -> list[str]:
    """What ``licence`` asks of a user: ``attribution``, ``non-commercial``,
    ``share-alike``, ``no-derivatives``; ``custom terms`` (``LicenseRef-``) or ``unknown``."""
    if licence not in SPDX_IDS:
        return ["custom terms" if _LICENSE_REF.match(licence or "") else "unknown"]
    terms = [] if licence in NO_ATTRIBUTION else ["attribution"]
    if "-NC" in licence:
        terms.append("non-commercial")
    if "-SA" in licence or licence in SHARE_ALIKE:
        terms.append("share-alike")
    if "-ND" in licence:
        terms.append("no-derivatives")
    return terms


def licence_url(licence: str) -> str:
    """The SPDX page of a licence id ("" for ``unknown`` and ``LicenseRef-``)."""
    return f"https://spdx.org/licenses/{licence}.html" if licence in SPDX_IDS else ""


def project_licence() -> str:
    """negobs's own licence (the installed package's metadata, from pyproject.toml), which
    the images negobs generates (``negobs synth photos``) carry; ``unknown`` if not found."""
    try:
        meta = metadata("negobs")
    except PackageNotFoundError:
        return "unknown"
    return (meta.get("License-Expression") or meta.get("License") or "unknown").strip()


def check_licence(licence: str) -> str:
    """An SPDX licence id from :data:`SPDX_IDS`, or ``LicenseRef-<name>``."""
    licence = (licence or "").strip()
    if licence in SPDX_IDS or _LICENSE_REF.match(licence):
        return licence
    known = {i.lower(): i for i in SPDX_IDS}
    hint = f" (did you mean {known[licence.lower()]}?)" if licence.lower() in known else ""
    raise UsageError(
        f"'{licence}' is not a known SPDX licence id{hint}: use e.g. CC-BY-4.0, CC0-1.0, "
        "CC-BY-SA-4.0, or LicenseRef-<name> for a custom licence", field="--licence")


def contributor_slug(contributor: str) -> str:
    """The file-name-safe form of a contributor's name (for batch ids)."""
    name = (contributor or "").strip()
    if not name or len(name) > 100 or any(ord(c) < 32 for c in name):
        raise UsageError("give the contributor's name (1-100 printable characters)",
                         field="--contributor")
    ascii_name = unicodedata.normalize("NFKD", name).encode("ascii", "ignore").decode()
    slug = re.sub(r"[^a-z0-9]+", "-", ascii_name.lower()).strip("-")
    return slug[:32] or "contributor"


def check_batch_id(batch: str) -> str:
    """A batch id: letters, digits, ``.``, ``_``, ``-``; at most 64 characters."""
    if not _BATCH_ID.match(batch or "") or batch in {".", ".."}:
        raise UsageError(f"invalid batch id '{batch}' (letters, digits, '.', '_', '-'; "
                         "at most 64 characters, not starting with '.' or '-')", field="--batch")
    return batch


def batch_taken(root: Path, batch: str) -> bool:
    """Whether a batch id is used (a batch folder or a labelling queue exists)."""
    return (root / RAW_DIR / batch).exists() or (root / LABELLING_DIR / batch).exists()


def default_batch_id(root: Path, contributor: str, today: dt.date) -> str:
    """``YYYYMMDD-<contributor-slug>-N`` with the first N not used yet."""
    base = f"{today:%Y%m%d}-{contributor_slug(contributor)}"
    n = 1
    while batch_taken(root, f"{base}-{n}"):
        n += 1
    return f"{base}-{n}"


#: File names that archivers and file managers add (macOS Finder, Windows Explorer):
#: skipped and listed, never refused.
JUNK_NAMES = frozenset({".DS_Store", "Thumbs.db", "desktop.ini", ".localized"})


def is_os_junk(rel: str) -> bool:
    """``__MACOSX/...``, AppleDouble ``._name``, ``.DS_Store``, ``Thumbs.db`` and similar."""
    parts = rel.replace("\\", "/").split("/")
    return "__MACOSX" in parts or parts[-1] in JUNK_NAMES or parts[-1].startswith("._")
