"""Unpack a zip or tar archive, member by member, only where every member stays inside the target.

Every member is checked before anything is written (docs/architecture.md invariant 8: nothing leaves its
folder): an absolute path, a drive letter, a ``..`` component, a link, a device or a FIFO refuses
the whole archive in one line naming the member. Backslashes count as separators (archives made on
Windows). Only regular files and folders are written; no permission bits, owners or times are
taken from the archive.
"""
from __future__ import annotations

import shutil
import stat
import tarfile
import zipfile
from pathlib import Path, PurePosixPath

from vprbench.errors import DatasetError


class ArchiveError(DatasetError):
    """An archive is unreadable or has a member that would land outside its folder."""


def safe_parts(name: str, archive: Path) -> tuple[str, ...]:
    """The path components of member ``name``, or :class:`ArchiveError` if it would leave the target."""
    text = name.replace("\\", "/")
    parts = PurePosixPath(text).parts
    bad = (text.startswith("/") or (len(text) > 1 and text[1] == ":") or any(p == ".." for p in parts)
           or "\x00" in text)
    if bad:
        raise ArchiveError(f"{archive.name}: member {name!r} points outside the folder it is unpacked into "
                           "(absolute path or '..'); refusing the whole archive — it is not the published file")
    return tuple(p for p in parts if p not in ("", "."))


def _is_zip_link(info: zipfile.ZipInfo) -> bool:
    return info.create_system == 3 and stat.S_ISLNK(info.external_attr >> 16)


def _copy_member(src, dest: Path) -> None:
    """Write one member's bytes (one place, so a test can fill the disk here)."""
    with open(dest, "wb") as out:
        shutil.copyfileobj(src, out, 1 << 20)


def unpack(archive: Path, target: Path) -> list[Path]:
    """Extract ``archive`` (zip, tar, tar.gz/bz2/xz) into ``target``; return the files written.

    Raises:
        ArchiveError: not an archive, unreadable, or a member is unsafe (nothing is written then).
        OSError: writing failed (e.g. the disk is full); the caller removes ``target``.
    """
    archive, target = Path(archive), Path(target)
    target.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    if zipfile.is_zipfile(archive):
        try:
            with zipfile.ZipFile(archive) as zf:
                members = zf.infolist()
                for info in members:
                    safe_parts(info.filename, archive)
                    if _is_zip_link(info):
                        raise ArchiveError(f"{archive.name}: member {info.filename!r} is a symbolic link; refusing "
                                           "the whole archive (links could point outside the folder)")
                for info in members:
                    dest = target.joinpath(*safe_parts(info.filename, archive))
                    if info.is_dir():
                        dest.mkdir(parents=True, exist_ok=True)
                        continue
                    dest.parent.mkdir(parents=True, exist_ok=True)
                    with zf.open(info) as src:
                        _copy_member(src, dest)
                    written.append(dest)
        except (zipfile.BadZipFile, zipfile.LargeZipFile, EOFError) as exc:
            raise ArchiveError(f"{archive.name} is a damaged zip archive ({exc}); delete it and download it again") \
                from None
        return written
    try:
        tf = tarfile.open(archive)
    except (tarfile.TarError, EOFError) as exc:
        with open(archive, "rb") as fh:
            head = fh.read(512).lstrip().lower()
        what = ("an HTML page (the server's error or login page?)" if head.startswith((b"<!doctype html", b"<html"))
                else " ".join(str(exc).split()))  # tarfile lists one reason per compression, one per line
        raise ArchiveError(f"{archive.name} is neither a zip nor a tar archive ({what}); delete it and download it "
                           "again") from None
    with tf:
        try:
            members = tf.getmembers()
        except (tarfile.TarError, EOFError, OSError) as exc:
            raise ArchiveError(f"{archive.name} is a damaged tar archive ({exc}); delete it and download it again") \
                from None
        for m in members:
            safe_parts(m.name, archive)
            if not (m.isfile() or m.isdir()):
                raise ArchiveError(f"{archive.name}: member {m.name!r} is a link or special file; refusing the whole "
                                   "archive (only files and folders are unpacked)")
        for m in members:
            dest = target.joinpath(*safe_parts(m.name, archive))
            if m.isdir():
                dest.mkdir(parents=True, exist_ok=True)
                continue
            dest.parent.mkdir(parents=True, exist_ok=True)
            src = tf.extractfile(m)
            if src is None:
                continue
            with src:
                _copy_member(src, dest)
            written.append(dest)
    return written
