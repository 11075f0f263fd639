"""An SSP package from a stranger, opened as input and never trusted: its entries' names, sizes and
XML are checked before anything is extracted or run.

    package = SspPackage.open(path)        # an .ssp (zip), a folder holding SystemStructure.ssd, or an .ssd
    root = package.xml("SystemStructure.ssd")
    fmu = package.extract("resources/Arm.fmu", into)

Refused, each with an SspPackageError naming the file, the entry and why:

- an entry whose name leaves the package (``../x``, ``/etc/x``, ``C:\\x``, a backslash path) or
  that another entry names again;
- an archive that unpacks to more than ``MAX_TOTAL_BYTES``, an entry of more than
  ``MAX_ENTRY_BYTES``, one compressed more than ``MAX_RATIO`` to 1 (a zip bomb), or more than
  ``MAX_ENTRIES`` entries, all judged from the zip's directory before a byte is inflated, and
  while inflating an entry that gives more than its directory declared;
- XML with a document type declaration (SSP files have none; it is where external entities and
  entity expansion bombs live), read by lxml with entities unresolved, no network and no DTD.

Extraction writes only the entries asked for, under the folder given, by a name checked above.
"""

from __future__ import annotations

import shutil
import zipfile
from dataclasses import dataclass
from pathlib import Path, PurePosixPath

from lxml import etree

SSD_NAME = "SystemStructure.ssd"
MAX_ENTRIES = 10_000
MAX_ENTRY_BYTES = 2 * 2**30  # an FMU with every platform's binaries is tens of MiB; 2 GiB is far past any
MAX_TOTAL_BYTES = 4 * 2**30
MAX_RATIO = 200  # FMUs and XML compress 3..20 to 1; a zip bomb 1000 to 1 and more
MAX_XML_BYTES = 64 * 2**20  # one SSD, SSV or SSM: tables of parameters, never this large
CHUNK = 1 << 20


class SspPackageError(ValueError):
    """A package refused before anything in it is used."""


class SspMissingEntry(SspPackageError):
    """A file the package refers to and does not hold: a problem of the package, no danger."""


def _parser() -> etree.XMLParser:
    """No entity is resolved, no DTD loaded, nothing fetched from the network; huge_tree off keeps
    lxml's own limits on depth and text size."""
    return etree.XMLParser(
        resolve_entities=False, no_network=True, load_dtd=False, dtd_validation=False, huge_tree=False
    )


def parse_xml(data: bytes, where: str):
    """The root element of an XML document from a package, or SspPackageError (a DOCTYPE, bad XML)."""
    if b"<!DOCTYPE" in data or b"<!ENTITY" in data:  # refused before the parser sees it
        raise SspPackageError(
            f"{where}: has a document type declaration; SSP files have none, and entities declared there "
            "(external files, expansion bombs) are refused unread"
        )
    try:
        tree = etree.fromstring(data, _parser()).getroottree()
    except etree.XMLSyntaxError as exc:
        raise SspPackageError(f"{where}: not well-formed XML: {exc}") from None
    if tree.docinfo.doctype or tree.docinfo.internalDTD is not None:
        raise SspPackageError(
            f"{where}: has a document type declaration ({tree.docinfo.doctype!r}); SSP files have none, "
            "and entities declared there (external files, expansion bombs) are refused unread"
        )
    return tree.getroot()


def _entry_problem(name: str) -> str | None:
    """Why an archive entry's name may not be used, or None."""
    if "\\" in name:
        return "has a backslash (a Windows path that may leave the package)"
    path = PurePosixPath(name)
    if path.is_absolute() or (len(name) > 1 and name[1] == ":"):
        return "is an absolute path"
    if ".." in path.parts:
        return "points outside the package (..)"
    return None


@dataclass
class SspPackage:
    """An opened package: a zip (``archive``) or a folder (``folder``); ``origin`` is what was given."""

    origin: Path
    archive: zipfile.ZipFile | None = None
    folder: Path | None = None
    ssd_name: str = SSD_NAME

    @classmethod
    def open(cls, path) -> SspPackage:
        path = Path(path)
        if path.is_dir():
            return cls(path, folder=path)
        if path.suffix.lower() == ".ssd":
            return cls(path, folder=path.parent, ssd_name=path.name)
        try:
            archive = zipfile.ZipFile(path)
        except FileNotFoundError:
            raise SspPackageError(f"{path}: no such file") from None
        except (zipfile.BadZipFile, OSError) as exc:
            raise SspPackageError(f"{path}: not an SSP archive (zip): {exc}") from None
        package = cls(path, archive=archive)
        package._check_directory()
        return package

    def _check_directory(self) -> None:
        """Every entry's name and declared size, before any is inflated."""
        infos = self.archive.infolist()
        if len(infos) > MAX_ENTRIES:
            raise SspPackageError(f"{self.origin}: {len(infos)} entries (at most {MAX_ENTRIES})")
        seen, total = set(), 0
        for info in infos:
            if problem := _entry_problem(info.filename):
                raise SspPackageError(f"{self.origin}: entry {info.filename!r} {problem}")
            if info.filename in seen:
                raise SspPackageError(f"{self.origin}: entry {info.filename!r} is in the archive twice")
            seen.add(info.filename)
            if info.file_size > MAX_ENTRY_BYTES:
                raise SspPackageError(
                    f"{self.origin}: entry {info.filename!r} unpacks to {info.file_size} bytes "
                    f"(at most {MAX_ENTRY_BYTES})"
                )
            ratio = info.file_size / max(info.compress_size, 1)
            if ratio > MAX_RATIO and info.file_size > CHUNK:
                raise SspPackageError(
                    f"{self.origin}: entry {info.filename!r} is compressed {ratio:.0f} to 1 "
                    f"(at most {MAX_RATIO} to 1): refused as a zip bomb"
                )
            total += info.file_size
        if total > MAX_TOTAL_BYTES:
            raise SspPackageError(f"{self.origin}: unpacks to {total} bytes (at most {MAX_TOTAL_BYTES})")

    def where(self, name: str) -> str:
        return f"{self.origin}:{name}" if self.archive is not None else str(self.folder / name)

    def has(self, name: str) -> bool:
        if _entry_problem(name):
            return False
        if self.archive is not None:
            return name in self.archive.NameToInfo
        return (self.folder / name).is_file()

    def check_name(self, name: str) -> None:
        """SspPackageError for a name that leaves the package, SspMissingEntry for one it lacks."""
        if problem := _entry_problem(name):
            raise SspPackageError(f"{self.origin}: the reference {name!r} {problem}")
        if self.folder is not None:
            inside = (self.folder / name).resolve()
            if not inside.is_relative_to(self.folder.resolve()):
                raise SspPackageError(f"{self.origin}: the reference {name!r} points outside the package folder")
        if not self.has(name):
            raise SspMissingEntry(f"{self.origin}: {name!r} is not in the package")

    def _chunks(self, name: str, limit: int):
        """The entry's bytes in chunks, stopped with an error past ``limit`` or what it declared."""
        self.check_name(name)
        if self.archive is None:
            path = self.folder / name
            if path.stat().st_size > limit:
                raise SspPackageError(f"{self.where(name)}: {path.stat().st_size} bytes (at most {limit})")
            with open(path, "rb") as f:
                while chunk := f.read(CHUNK):
                    yield chunk
            return
        info = self.archive.getinfo(name)
        declared = min(info.file_size, limit)
        if info.file_size > limit:
            raise SspPackageError(f"{self.where(name)}: {info.file_size} bytes (at most {limit})")
        got = 0
        try:
            with self.archive.open(info) as f:
                while chunk := f.read(CHUNK):
                    got += len(chunk)
                    if got > declared:
                        raise SspPackageError(f"{self.where(name)}: gives more bytes than the {declared} it declares")
                    yield chunk
        except (zipfile.BadZipFile, OSError, EOFError) as exc:  # a CRC or length mismatch, a broken stream
            raise SspPackageError(f"{self.where(name)}: cannot be read: {exc}") from None

    def read(self, name: str, limit: int = MAX_XML_BYTES) -> bytes:
        return b"".join(self._chunks(name, limit))

    def xml(self, name: str):
        """The root element of an XML entry, read safely (parse_xml)."""
        return parse_xml(self.read(name), self.where(name))

    def extract(self, name: str, into: Path) -> Path:
        """Write one entry under ``into`` (created) by its checked name; returns the file."""
        target = Path(into) / name
        if self.archive is None:  # a folder: the file is used where it is
            self.check_name(name)
            return (self.folder / name).resolve()
        target.parent.mkdir(parents=True, exist_ok=True)
        part = target.with_name(target.name + ".part")
        try:
            with open(part, "wb") as out:
                for chunk in self._chunks(name, MAX_ENTRY_BYTES):
                    out.write(chunk)
        except BaseException:
            part.unlink(missing_ok=True)
            raise
        part.replace(target)
        return target

    def close(self) -> None:
        if self.archive is not None:
            self.archive.close()


def remove_tree(path: Path) -> None:
    shutil.rmtree(path, ignore_errors=True)
