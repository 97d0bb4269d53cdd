"""Download, verify, unpack and install one catalogue dataset under the data root — all or nothing.

On disk, under the data root (:func:`data_root`)::

    <root>/<name>/                      the dataset, in the layout vprbench reads, with
    <root>/<name>/.vprbench-dataset.json  its manifest, written before the folder gets its name
    <root>/.downloads/<name>/<file>     downloaded files (``<file>.part`` while incomplete)
    <root>/.downloads/pins.json         SHA-256 digests the user vouched for (trust on first use)
    <root>/.<name>.partial-<random>/    unpacking in progress (never read as a dataset)

The order makes every failure safe: a file is downloaded whole (resumable) before it is checked; its
SHA-256 is compared with the catalogue's, or the user's pin, **before** anything is unpacked (a file
whose digest nobody published is unpacked only with ``trust_unverified``, which pins the digest so
the next download of it is checked — once it unpacked and converted, never before: a corrupt file or an
HTML error page is not pinned —, or an explicit ``sha256``); the archive is unpacked and converted
in a hidden sibling folder, the manifest is written into it, and only then is it renamed to
``<root>/<name>`` — one atomic step. An interrupted, full-disk or corrupt attempt leaves no folder
under the dataset's name; :func:`installed` reads only folders with a complete manifest.
"""
from __future__ import annotations

import json
import os
import re
import secrets
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from vprbench.errors import DatasetError

from .catalogue import Entry, RemoteFile

MANIFEST = ".vprbench-dataset.json"
DOWNLOADS = ".downloads"
PINS = "pins.json"
_HEX = re.compile(r"^[0-9a-f]{64}$")


def data_root(root: str | Path | None = None) -> Path:
    """Where datasets are installed: ``root``, else ``$VPRBENCH_DATA_ROOT``, else
    ``$XDG_DATA_HOME/vprbench/datasets`` (``~/.local/share/vprbench/datasets``)."""
    if root:
        return Path(str(root)).expanduser()
    if os.environ.get("VPRBENCH_DATA_ROOT"):
        return Path(os.environ["VPRBENCH_DATA_ROOT"]).expanduser()
    base = os.environ.get("XDG_DATA_HOME") or os.path.join("~", ".local", "share")
    return Path(base).expanduser() / "vprbench" / "datasets"


def read_manifest(folder: Path) -> dict | None:
    """The manifest of a complete download in ``folder``, or ``None`` (absent, unreadable, incomplete)."""
    try:
        data = json.loads((Path(folder) / MANIFEST).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) and data.get("status") == "complete" else None


def installed(entry: Entry, root: Path) -> dict | None:
    """The manifest of ``entry`` under ``root`` if it is installed at its current catalogue version."""
    manifest = read_manifest(Path(root) / entry.name)
    return manifest if manifest and manifest.get("version") == entry.version else None


# ------------------------------------------------------------------------------ pins
def _pins_path(root: Path) -> Path:
    return Path(root) / DOWNLOADS / PINS


def read_pins(root: Path) -> dict[str, dict]:
    try:
        pins = json.loads(_pins_path(root).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    return pins if isinstance(pins, dict) else {}


def _write_pins(root: Path, pins: dict[str, dict]) -> None:
    from vprbench.store.atomic import atomic_write_text

    atomic_write_text(_pins_path(root), json.dumps(pins, indent=2, sort_keys=True) + "\n")


def parse_sha256_options(items: list[str] | None, entry: Entry) -> dict[str, str]:
    """``--sha256 FILE=HEX`` (or a bare ``HEX`` for an entry with one unverified file) → {file: hex}.

    Raises:
        DatasetError: malformed, not 64 hex digits, or an unknown file name.
    """
    out: dict[str, str] = {}
    names = [f.filename for f in entry.files]
    for item in items or []:
        name, sep, digest = item.rpartition("=")
        if not sep:
            unverified = [f.filename for f in entry.files if f.sha256 is None]
            if len(unverified) != 1:
                raise DatasetError(f"--sha256 {item}: {entry.name} has several files ({', '.join(names)}); "
                                   "write --sha256 FILE=HEX")
            name = unverified[0]
        digest = digest.strip().lower()
        if name not in names:
            raise DatasetError(f"--sha256 {item}: {entry.name} has no file {name!r}; its files: {', '.join(names)}")
        if not _HEX.match(digest):
            raise DatasetError(f"--sha256 {item}: a SHA-256 is 64 hexadecimal digits")
        out[name] = digest
    return out


# ------------------------------------------------------------------------------ install
@dataclass
class Outcome:
    """What :func:`install` did: the dataset folder, whether it was already there, and notes."""

    folder: Path
    already: bool = False
    notes: list[str] = field(default_factory=list)


MIRROR_SCHEMES = ("http", "https", "file")


def check_mirror(mirror: str) -> str:
    """``--mirror`` as given, if it is an ``http://``, ``https://`` or ``file://`` URL with a place.

    Raises:
        DatasetError: anything else (a bare folder gets the ``file://`` URL to give instead).
    """
    from urllib.parse import urlsplit

    parts = urlsplit(mirror.strip())
    if parts.scheme.lower() in MIRROR_SCHEMES and (parts.netloc or (parts.scheme.lower() == "file" and parts.path)):
        return mirror.strip()
    hint = (f" (for the folder {mirror!r}: --mirror {Path(mirror).expanduser().resolve().as_uri()})"
            if mirror.strip() and not parts.scheme else "")
    raise DatasetError(f"--mirror {mirror!r} is not an http(s):// or file:// URL; give e.g. --mirror "
                       f"https://HOST/PATH or --mirror file:///ABSOLUTE/FOLDER{hint}")


def _expected(file: RemoteFile, entry: Entry, pins: dict, given: dict[str, str]) -> tuple[str | None, str]:
    """The digest a file must have and where it comes from (``None``: nobody vouched for one)."""
    key = f"{entry.name}/{file.filename}"
    if file.sha256:
        return file.sha256, file.sha256_origin
    if file.filename in given:
        return given[file.filename], "given with --sha256"
    if key in pins:
        return pins[key]["sha256"], pins[key].get("origin", "pinned")
    return None, file.sha256_origin


def install(entry: Entry, root: Path, *, mirror: str | None = None, sha256: dict[str, str] | None = None,
            trust_unverified: bool = False, force: bool = False, keep_archives: bool = False,
            say: Callable[[str], None] = print, fetch_options: dict | None = None) -> Outcome:
    """Fetch, check, unpack and convert ``entry`` into ``root/<name>`` (see the module docstring).

    Args:
        mirror: base URL to fetch ``<mirror>/<name>/<file>`` from instead of the catalogue's URLs
            (the digests are checked all the same).
        sha256: digests the user gives for unpublished files (``--sha256``).
        trust_unverified: unpack files whose digest nobody published, pinning what was computed.
        force: install again over a complete download.
        keep_archives: keep the downloaded files after a successful install.
        fetch_options: passed to :func:`.fetch.fetch` (retries, backoff, timeout, progress).

    Raises:
        DatasetError: no direct download, unreachable, checksum mismatch, unverified digest,
            unsafe or damaged archive, full disk, or a folder in the way.
    """
    if mirror is not None:
        mirror = check_mirror(mirror)
    root = data_root(root)
    target = root / entry.name
    if not entry.downloadable:
        raise DatasetError(f"{entry.name} has no direct download: {entry.manual} — the dataset folder is {target}")
    if installed(entry, root) and not force:
        return Outcome(target, already=True)
    if target.exists() and read_manifest(target) is None and not force:
        raise DatasetError(f"{target} exists but is not a complete vprbench download (no {MANIFEST}); move it away, "
                           "or pass --force to replace it")
    downloads = root / DOWNLOADS / entry.name
    pins, given = read_pins(root), dict(sha256 or {})
    checked: list[dict] = []
    new_pins: dict[str, dict] = {}  # written once the files unpacked and converted (a corrupt file is never pinned)
    for f in entry.files:
        url = f"{mirror.rstrip('/')}/{entry.name}/{f.filename}" if mirror else f.url
        record, pin = _fetch_checked(entry, f, url, downloads, root, pins, given, trust_unverified, fetch_options)
        checked.append(record)
        if pin is not None:
            new_pins[f"{entry.name}/{f.filename}"] = pin
    notes = _unpack_or_forget(entry, root, downloads, checked, new_pins)
    if new_pins:  # only what unpacked and converted becomes the digest later downloads must have
        _write_pins(root, {**read_pins(root), **new_pins})
        for key, pin in new_pins.items():
            if pin["origin"] != "given with --sha256":
                say(f"{entry.name}: {key.split('/', 1)[1]} had no published SHA-256; pinned {pin['sha256']} in "
                    f"{_pins_path(root)}")
    if not keep_archives:
        shutil.rmtree(downloads, ignore_errors=True)
    return Outcome(target, notes=notes)


def _fetch_checked(entry: Entry, f: RemoteFile, url: str, downloads: Path, root: Path, pins: dict,
                   given: dict[str, str], trust_unverified: bool, fetch_options: dict | None) -> tuple[dict, dict | None]:
    """Fetch one file (unless it is already in ``downloads``) and check its digest: ``(its record for
    the manifest, the pin to write once it unpacked — or None)``.

    Raises:
        DatasetError: the digest differs from the one expected (the file is deleted), or nobody
            vouched for one and ``trust_unverified`` is off.
    """
    from .fetch import fetch, sha256_of

    path = downloads / f.filename
    if path.is_file():
        digest, how = sha256_of(path), "already downloaded"
    else:
        got = fetch(url, downloads, f.filename, **(fetch_options or {}))
        digest, how = got.sha256, f"downloaded from {url}"
    want, origin = _expected(f, entry, pins, given)
    if want is not None and digest != want:
        path.unlink()
        key = f"{entry.name}/{f.filename}"
        pinned = (f" If you trust the new file, remove {key!r} from {_pins_path(root)} and download it again "
                  "with --trust-unverified or --sha256." if not f.sha256 and f.filename not in given
                  and key in pins else "")
        raise DatasetError(f"{entry.name}: {f.filename} ({how}) has SHA-256 {digest}, expected {want} ({origin}); "
                           "the file was deleted and nothing was unpacked — run the command again to download it "
                           "anew, and if it fails again the source has changed (see docs/datasets-download.md)."
                           + pinned)
    pin = None
    if want is None:
        if not trust_unverified:
            raise DatasetError(
                f"{entry.name}: {f.filename} has no published SHA-256 ({origin}); it was downloaded to {path} "
                f"with SHA-256 {digest}. Nothing was unpacked: check that digest against a copy you trust, then "
                f"rerun with --sha256 {f.filename}={digest}, or with --trust-unverified to unpack it and pin "
                "this digest for later downloads")
        origin = f"trusted on first use ({time.strftime('%Y-%m-%d')}, --trust-unverified)"
        pin = {"sha256": digest, "origin": origin, "url": url}
    elif f.filename in given:
        pin = {"sha256": digest, "origin": "given with --sha256", "url": url}
    return {"file": f.filename, "url": url, "sha256": digest, "sha256_origin": origin}, pin


def _unpack_or_forget(entry: Entry, root: Path, downloads: Path, checked: list[dict], new_pins: dict) -> list[str]:
    """:func:`_unpack_and_rename`; where it fails on a file vouched for only now (``new_pins``),
    nothing is pinned (a damaged archive is deleted, to be fetched anew).

    Raises:
        DatasetError: naming what failed and what was kept or deleted.
    """
    from .archive import ArchiveError
    from .convert import ConversionError

    try:
        return _unpack_and_rename(entry, root, downloads, checked)
    except ArchiveError as exc:
        if not new_pins:
            raise
        for key in new_pins:  # vouched for only now and no archive: fetched anew next time, never pinned
            (downloads / key.split("/", 1)[1]).unlink(missing_ok=True)
        raise DatasetError(f"{str(exc).removesuffix('; delete it and download it again')}; nothing was pinned and "
                           f"the file was deleted from {downloads} — run the command again to download it anew") \
            from None
    except ConversionError as exc:
        if not new_pins:
            raise
        raise DatasetError(f"{exc}; nothing was pinned — the downloaded file is kept in {downloads} (delete it to "
                           "download it anew)") from None


def _unpack_and_rename(entry: Entry, root: Path, downloads: Path, checked: list[dict]) -> list[str]:
    """Unpack the checked files into a hidden sibling, convert, write the manifest, rename."""
    from vprbench.store.atomic import describe_os_error

    from .archive import unpack
    from .convert import CONVERTERS

    for stale in root.glob(f".{entry.name}.partial-*"):  # left by a killed earlier attempt
        shutil.rmtree(stale, ignore_errors=True)
    work = root / f".{entry.name}.partial-{secrets.token_hex(4)}"
    try:
        raw: dict[str, Path] = {}
        for f in entry.files:
            src = downloads / f.filename
            if f.unpack:
                unpack(src, work / "raw" / f.filename)
                raw[f.filename] = work / "raw" / f.filename
            else:
                raw[f.filename] = src
        layout = work / "layout"
        layout.mkdir(parents=True)
        notes = CONVERTERS[entry.convert](raw, layout, dict(entry.defaults))
        manifest = {"status": "complete", "name": entry.name, "version": entry.version, "kind": entry.kind,
                    "files": checked, "notes": notes, "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                    "licence": entry.licence, "citation": entry.citation}
        (layout / MANIFEST).write_text(json.dumps(manifest, indent=2) + "\n", encoding="utf-8")
        target = root / entry.name
        if target.exists():  # --force over an earlier download: move it aside, then swap
            old = root / f".{entry.name}.partial-old-{secrets.token_hex(4)}"
            os.replace(target, old)
            os.replace(layout, target)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(layout, target)
        return notes
    except OSError as exc:
        raise DatasetError(f"{entry.name}: unpacking into {root} failed ({describe_os_error(exc, root)}); nothing was "
                           "installed and the downloaded files are kept — free space or choose another --root and run "
                           "the command again") from None
    finally:
        shutil.rmtree(work, ignore_errors=True)
