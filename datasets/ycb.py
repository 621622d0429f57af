"""The YCB object set (google_16k scans): catalogue, resumable download, verified cache, safe extraction.

Cache layout under `<cache_dir>/ycb/`:
  archives/<id>_google_16k.tgz        the archive as downloaded
  archives/<id>_google_16k.tgz.json   {"url", "sha256", "size"}: re-checked on every use
  meshes/<id>/google_16k/textured.obj the extracted scan (+ textured.mtl, texture if shipped)
  meshes/<id>/.archive_sha256         which archive the extracted files came from
Every file is written under a temporary name unique to the process and renamed into place, so an
interrupted run leaves nothing that a later run would mistake for a finished file.
"""

from __future__ import annotations

import csv
import gzip
import http.client
import io
import json
import os
import posixpath
import shutil
import tarfile
import tempfile
import time
import zlib
from importlib import resources
from pathlib import Path
from typing import BinaryIO
from urllib.error import HTTPError
from urllib.parse import urljoin, urlsplit
from urllib.request import Request, url2pathname, urlopen

from gomp_data.errors import ConfigError, ObjectUnavailable, SourceError
from gomp_data.files import atomic_path, atomic_write_json, atomic_write_text, default_cache_dir, replace_dir, sha256_file

from .base import ObjectEntry, ObjectSpec, Progress

DEFAULT_BASE_URL = "http://ycb-benchmarks.s3-website-us-east-1.amazonaws.com/data/"
NO_SCAN = "no google_16k scan upstream"
MESH_IN_ARCHIVE = "google_16k/textured.obj"
_CHUNK = 1 << 16
_CORRUPT = (tarfile.TarError, EOFError, zlib.error, gzip.BadGzipFile)


def load_families() -> dict[str, str]:
    """The shape families of the catalogue's `family` column, each with the reason for grouping
    its members (package data, `ycb_families.tsv`)."""
    text = resources.files(__package__).joinpath("ycb_families.tsv").read_text("utf-8")
    return {row["family"]: row["reason"] for row in csv.DictReader(io.StringIO(text), delimiter="\t")}


def load_catalogue() -> list[ObjectEntry]:
    """The 103 official ids with published masses and shape families, shipped as package data (no
    network needed)."""
    text = resources.files(__package__).joinpath("ycb_catalogue.tsv").read_text("utf-8")
    rows = csv.DictReader(io.StringIO(text), delimiter="\t")
    entries = [
        ObjectEntry(
            object_id=row["object_id"],
            available=row["google_16k"] == "1",
            mass=float(row["mass_kg"]) if row["mass_kg"] else None,
            reason=None if row["google_16k"] == "1" else NO_SCAN,
            family=row["family"],
        )
        for row in rows
    ]
    return sorted(entries, key=lambda e: e.object_id)


def mirror_base_url(mirror: str | os.PathLike | None) -> str:
    """Normalise a mirror (http(s) URL, file:// URL or folder) to a base URL ending in '/'.

    One representation for all three keeps the download code single-path and gives provenance a URL.
    """
    if mirror is None:
        return DEFAULT_BASE_URL
    text = os.fspath(mirror)
    parts = urlsplit(text)
    if parts.scheme in ("http", "https"):
        base = text
    elif parts.scheme in ("file", ""):
        folder = Path(url2pathname(parts.path) if parts.scheme else text).expanduser().resolve()
        if not folder.is_dir():
            raise ConfigError(f"YCB mirror folder {folder} does not exist")
        base = folder.as_uri()
    else:
        raise ConfigError(f"YCB mirror {text!r}: expected an http(s):// or file:// URL or a folder")
    return base if base.endswith("/") else base + "/"


def unsafe_member_reason(member: tarfile.TarInfo) -> str | None:
    """Why extracting `member` could write outside the target folder or create a device; None if safe."""
    if posixpath.isabs(member.name):
        return "absolute path"
    if ".." in member.name.split("/"):
        return "'..' path component"
    if member.isdev():
        return "device or fifo"
    if member.issym() or member.islnk():
        # Symlink targets are relative to the link's folder, hard-link targets to the archive root.
        base = posixpath.dirname(member.name) if member.issym() else ""
        resolved = posixpath.normpath(posixpath.join(base, member.linkname))
        if posixpath.isabs(member.linkname) or resolved == ".." or resolved.startswith("../"):
            return f"link to {member.linkname!r} outside the archive"
    return None


def _retryable(error: Exception) -> bool:
    """Client errors (404, 403, ...) will not go away by asking again; everything else might."""
    if isinstance(error, HTTPError):
        return error.code >= 500 or error.code in (408, 429)
    return True


def _resumed_total(resp: http.client.HTTPResponse, done: int) -> int | None:
    """Total size from a 206 reply's Content-Range, checking the server resumed where we stopped."""
    unit_range, _, total = resp.headers.get("Content-Range", "").partition("/")
    start = unit_range.removeprefix("bytes ").split("-")[0]
    if start != str(done):
        raise ConnectionError(f"server resumed at {unit_range!r}, expected byte {done}")
    return int(total) if total.isdigit() else None


class YcbSource:
    """YCB google_16k scans from the official server or a mirror with the same layout."""

    name = "ycb"

    def __init__(
        self,
        mirror: str | os.PathLike | None = None,
        cache_dir: str | os.PathLike | None = None,
        *,
        timeout: float = 30.0,
        retries: int = 3,
        backoff: float = 0.5,
    ) -> None:
        """`timeout` bounds each connect/read; a dropped transfer is resumed up to `retries` times,
        waiting backoff·2^k seconds before retry k."""
        self.base_url = mirror_base_url(mirror)
        self.root = Path(cache_dir if cache_dir is not None else default_cache_dir()) / "ycb"
        self.timeout = timeout
        self.retries = retries
        self.backoff = backoff
        self._entries = load_catalogue()
        self._by_id = {e.object_id: e for e in self._entries}

    def entries(self) -> list[ObjectEntry]:
        return list(self._entries)

    def fetch(self, object_id: str, progress: Progress | None = None) -> ObjectSpec:
        entry = self._entry(object_id)
        record = self._cached_record(object_id) or self._download(object_id, progress)
        mesh = self._extracted_mesh(object_id, record["sha256"])
        provenance = {
            "source": "ycb",
            "url": record["url"],
            "archive_sha256": record["sha256"],
            "mesh": MESH_IN_ARCHIVE,
        }
        return ObjectSpec(object_id, mesh, entry.mass, provenance)

    def _entry(self, object_id: str) -> ObjectEntry:
        entry = self._by_id.get(object_id)
        if entry is None:
            raise SourceError(f"{object_id}: not a YCB object id")
        if not entry.available:
            raise SourceError(f"{object_id}: {entry.reason}")
        return entry

    def _archive_paths(self, object_id: str) -> tuple[Path, Path]:
        archive = self.root / "archives" / f"{object_id}_google_16k.tgz"
        return archive, archive.with_name(archive.name + ".json")

    def _discard(self, object_id: str) -> None:
        """Drop a cached archive and its record so the next fetch downloads it afresh."""
        for path in self._archive_paths(object_id):
            path.unlink(missing_ok=True)

    def _cached_record(self, object_id: str) -> dict | None:
        """The cached archive's record if the archive still hashes to it; otherwise discard both."""
        archive, record_path = self._archive_paths(object_id)
        try:
            record = json.loads(record_path.read_text())
            if sha256_file(archive) == record["sha256"]:
                return record
        except (OSError, ValueError, KeyError, TypeError):
            pass
        self._discard(object_id)
        return None

    def _download(self, object_id: str, progress: Progress | None) -> dict:
        """Fetch the archive to a per-process temporary file, record its hash, then rename it in."""
        archive, record_path = self._archive_paths(object_id)
        url = urljoin(self.base_url, f"google/{archive.name}")
        try:
            with atomic_path(archive) as tmp:
                with open(tmp, "w+b") as f:
                    self._transfer(url, f, progress)
                record = {"url": url, "sha256": sha256_file(tmp), "size": os.path.getsize(tmp)}
                # Record first: a crash before the rename leaves a record without archive, which re-fetches.
                atomic_write_json(record_path, record)
        except (FileNotFoundError, HTTPError) as e:
            if isinstance(e, FileNotFoundError) or e.code == 404:
                raise ObjectUnavailable(f"{object_id}: not on this mirror ({url})") from e
            raise SourceError(f"{object_id}: download of {url} failed: {e}") from e
        except (OSError, http.client.HTTPException) as e:
            raise SourceError(f"{object_id}: download of {url} failed: {e}") from e
        return record

    def _transfer(self, url: str, f: BinaryIO, progress: Progress | None) -> None:
        if urlsplit(url).scheme == "file":
            self._copy_local(Path(url2pathname(urlsplit(url).path)), f, progress)
        else:
            self._http_download(url, f, progress)

    @staticmethod
    def _copy_local(src: Path, f: BinaryIO, progress: Progress | None) -> None:
        total = src.stat().st_size
        with open(src, "rb") as s:
            while chunk := s.read(_CHUNK):
                f.write(chunk)
                if progress:
                    progress(f.tell(), total)

    def _http_download(self, url: str, f: BinaryIO, progress: Progress | None) -> None:
        """Retry transient failures with exponential backoff, resuming from the bytes already written."""
        for attempt in range(self.retries + 1):
            try:
                self._http_attempt(url, f, progress)
                return
            except (OSError, http.client.HTTPException) as e:
                if attempt == self.retries or not _retryable(e):
                    raise
            time.sleep(self.backoff * 2**attempt)

    def _http_attempt(self, url: str, f: BinaryIO, progress: Progress | None) -> None:
        """One GET, with a Range header when `f` already holds a prefix; short replies raise."""
        done = f.seek(0, os.SEEK_END)
        headers = {"User-Agent": "gomp-data"} | ({"Range": f"bytes={done}-"} if done else {})
        with urlopen(Request(url, headers=headers), timeout=self.timeout) as resp:
            if resp.status == 206:
                total = _resumed_total(resp, done)
            else:  # the server ignored the Range header: start over
                f.seek(0)
                f.truncate()
                done = 0
                length = resp.headers.get("Content-Length")
                total = int(length) if length and length.isdigit() else None
            while chunk := resp.read(_CHUNK):
                f.write(chunk)
                done += len(chunk)
                if progress:
                    progress(done, total)
        if total is not None and done < total:
            raise ConnectionError(f"connection closed after {done} of {total} bytes")

    def _extracted_mesh(self, object_id: str, archive_sha256: str) -> Path:
        """The extracted mesh, re-extracting when the files on disk came from another archive."""
        target = self.root / "meshes" / object_id
        mesh = target / MESH_IN_ARCHIVE
        marker = target / ".archive_sha256"
        if not (mesh.is_file() and marker.is_file() and marker.read_text().strip() == archive_sha256):
            self._extract(object_id, target, archive_sha256)
        return mesh

    def _extract(self, object_id: str, target: Path, archive_sha256: str) -> None:
        """Check every member, extract into a per-process staging folder, then rename it to `target`."""
        archive, _ = self._archive_paths(object_id)
        target.parent.mkdir(parents=True, exist_ok=True)
        staging = Path(tempfile.mkdtemp(prefix=f".{object_id}.{os.getpid()}.", dir=target.parent))
        try:
            self._safe_extract(object_id, archive, staging)
            extracted = staging / object_id
            if not (extracted / MESH_IN_ARCHIVE).is_file():
                self._discard(object_id)
                raise SourceError(f"{object_id}: archive {archive.name} has no {object_id}/{MESH_IN_ARCHIVE}")
            atomic_write_text(extracted / ".archive_sha256", archive_sha256 + "\n")
            replace_dir(extracted, target)
        finally:
            shutil.rmtree(staging, ignore_errors=True)

    def _safe_extract(self, object_id: str, archive: Path, staging: Path) -> None:
        """Refuse unsafe members by name; a corrupt or truncated archive is dropped from the cache."""
        try:
            with tarfile.open(archive, "r:gz") as tar:
                members = tar.getmembers()
                for member in members:
                    reason = unsafe_member_reason(member)
                    if reason:
                        self._discard(object_id)
                        raise SourceError(f"{object_id}: refusing archive member {member.name!r} ({reason})")
                tar.extractall(staging, members=members, filter="data")
        except _CORRUPT as e:
            self._discard(object_id)
            raise SourceError(
                f"{object_id}: archive {archive.name} is corrupt or truncated ({e}); "
                "removed from the cache, the next fetch downloads it again"
            ) from e
