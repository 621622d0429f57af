"""Object sources against real files: the shared YCB mirror, loopback HTTP, generated meshes."""

from __future__ import annotations

import http.server
import io
import re
import socket
import tarfile
import threading
import time
import urllib.parse
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest
import trimesh

from gomp_data.datasets import (
    FolderSource,
    ObjectSource,
    PrimitivesSource,
    YcbSource,
    default_cache_dir,
    open_source,
)
from gomp_data.errors import ConfigError, ObjectUnavailable, SourceError
from gomp_data.files import sha256_file

SMALL = "009_gelatin_box"
OTHER = "040_large_marker"
NO_SCAN = (
    {"001_chips_can", "041_small_marker", "049_small_clamp"}
    | {f"072-{c}_toy_airplane" for c in "fghijk"}
    | {f"073-{c}_lego_duplo" for c in "hijklm"}
)


def archive_of(mirror: Path, object_id: str) -> Path:
    return mirror / "google" / f"{object_id}_google_16k.tgz"


def fast(mirror: str | Path, cache: Path, **kw) -> YcbSource:
    """A source with test-sized timeouts so failures show up in well under a second."""
    return YcbSource(mirror, cache, **({"timeout": 2.0, "retries": 2, "backoff": 0.01} | kw))


# --- loopback HTTP mirror ----------------------------------------------------------------------


class MirrorHandler(http.server.BaseHTTPRequestHandler):
    """Serves server.root with Range support; the first server.drops replies stop halfway."""

    def do_GET(self) -> None:
        self.server.log.append((self.path, self.headers.get("Range")))
        path = (self.server.root / urllib.parse.unquote(self.path).lstrip("/")).resolve()
        if not (path.is_relative_to(self.server.root) and path.is_file()):
            self.send_error(404)
            return
        data = path.read_bytes()
        start = int(self.headers.get("Range", "bytes=0-").removeprefix("bytes=").split("-")[0])
        body = data[start:]
        self.send_response(206 if start else 200)
        if start:
            self.send_header("Content-Range", f"bytes {start}-{len(data) - 1}/{len(data)}")
        self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        if self.server.drops:
            self.server.drops -= 1
            body = body[: len(body) // 2]
            self.close_connection = True
        self.wfile.write(body)

    def log_message(self, *args) -> None:
        pass


@pytest.fixture
def serve() -> Iterator:
    """Start loopback HTTP servers for a folder; returns (base_url, server)."""
    servers = []

    def start(root: Path, drops: int = 0) -> tuple[str, http.server.ThreadingHTTPServer]:
        server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), MirrorHandler)
        server.root, server.drops, server.log = root.resolve(), drops, []
        threading.Thread(target=server.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True).start()
        servers.append(server)
        return f"http://127.0.0.1:{server.server_address[1]}/", server

    yield start
    for server in servers:
        server.shutdown()
        server.server_close()


def closed_port_url() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    return f"http://127.0.0.1:{port}/"


# --- YCB ---------------------------------------------------------------------------------------


def test_catalogue_lists_all_ids_and_marks_missing_scans(mirror: Path, tmp_path: Path) -> None:
    entries = YcbSource(mirror, tmp_path).entries()
    ids = [e.object_id for e in entries]
    assert ids == sorted((mirror / "ids.txt").read_text().split()) and len(ids) == 103
    unavailable = {e.object_id for e in entries if not e.available}
    assert unavailable == NO_SCAN
    assert {e.reason for e in entries if not e.available} == {"no google_16k scan upstream"}
    assert all(e.reason is None for e in entries if e.available)
    by_id = {e.object_id: e for e in entries}
    assert by_id[SMALL].mass == pytest.approx(0.097)


def test_fetch_unavailable_or_unknown_raises(mirror: Path, tmp_path: Path) -> None:
    source = YcbSource(mirror, tmp_path)
    with pytest.raises(SourceError, match="001_chips_can.*no google_16k scan"):
        source.fetch("001_chips_can")
    with pytest.raises(SourceError, match="999_nothing"):
        source.fetch("999_nothing")
    with pytest.raises(ObjectUnavailable, match="023_wine_glass: not on this mirror"):  # upstream only, not mirrored
        source.fetch("023_wine_glass")


@pytest.mark.parametrize("as_url", [False, True], ids=["folder", "file-url"])
def test_fetch_from_local_mirror(mirror: Path, tmp_path: Path, as_url: bool) -> None:
    calls = []
    source = YcbSource(mirror.as_uri() if as_url else str(mirror), tmp_path)
    spec = source.fetch(SMALL, lambda done, total: calls.append((done, total)))
    size = archive_of(mirror, SMALL).stat().st_size
    assert calls[-1] == (size, size)
    assert spec.mesh_path == tmp_path / "ycb" / "meshes" / SMALL / "google_16k" / "textured.obj"
    assert spec.mesh_path.stat().st_size > 1_000_000
    assert (spec.mesh_path.parent / "textured.mtl").is_file()
    assert spec.mass == pytest.approx(0.097)
    assert spec.provenance == {
        "source": "ycb",
        "url": archive_of(mirror.resolve(), SMALL).as_uri(),
        "archive_sha256": sha256_file(archive_of(mirror, SMALL)),
        "mesh": "google_16k/textured.obj",
    }


def test_cached_object_needs_no_mirror(mirror: Path, tmp_path: Path) -> None:
    first = YcbSource(mirror, tmp_path).fetch(SMALL)
    again = fast(closed_port_url(), tmp_path, retries=0).fetch(SMALL)
    assert again == first


def test_fetch_over_http_resumes_a_dropped_connection(mirror: Path, tmp_path: Path, serve) -> None:
    url, server = serve(mirror, drops=1)
    calls = []
    spec = fast(url, tmp_path).fetch(OTHER, lambda done, total: calls.append((done, total)))
    archive = archive_of(mirror, OTHER)
    assert calls[-1] == (archive.stat().st_size, archive.stat().st_size)
    assert spec.provenance["archive_sha256"] == sha256_file(archive)
    assert spec.provenance["url"] == f"{url}google/{archive.name}"
    (_, first_range), (_, resume_range) = server.log
    assert first_range is None
    assert resume_range == f"bytes={archive.stat().st_size // 2}-"
    assert spec.mesh_path.is_file()


def test_http_not_found_is_not_retried(mirror: Path, tmp_path: Path, serve) -> None:
    url, server = serve(mirror)  # 023_wine_glass has a scan upstream but not in this mirror
    with pytest.raises(ObjectUnavailable, match="023_wine_glass: not on this mirror"):
        fast(url, tmp_path).fetch("023_wine_glass")
    assert len(server.log) == 1


def test_unreachable_mirror_fails_quickly(tmp_path: Path) -> None:
    start = time.monotonic()
    with pytest.raises(SourceError, match=SMALL):
        fast(closed_port_url(), tmp_path).fetch(SMALL)
    assert time.monotonic() - start < 5
    assert not list((tmp_path / "ycb" / "archives").iterdir())  # no partial file left behind


def write_tgz(path: Path, members: list[tuple[tarfile.TarInfo, bytes]]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with tarfile.open(path, "w:gz") as tar:
        for info, data in members:
            info.size = len(data)
            tar.addfile(info, io.BytesIO(data))


def member(name: str, kind: bytes = tarfile.REGTYPE, link: str = "") -> tarfile.TarInfo:
    info = tarfile.TarInfo(name)
    info.type, info.linkname = kind, link
    return info


@pytest.mark.parametrize(
    ("bad", "shown"),
    [
        (member("../evil.txt"), "../evil.txt"),
        (member(f"{SMALL}/../../evil.txt"), f"{SMALL}/../../evil.txt"),
        (member("/tmp/evil.txt"), "/tmp/evil.txt"),
        (member(f"{SMALL}/google_16k/link", tarfile.SYMTYPE, "../../../evil.txt"), f"{SMALL}/google_16k/link"),
        (member(f"{SMALL}/hard", tarfile.LNKTYPE, "/etc/passwd"), f"{SMALL}/hard"),
        (member(f"{SMALL}/tty", tarfile.CHRTYPE), f"{SMALL}/tty"),
    ],
    ids=["dotdot", "nested-dotdot", "absolute", "symlink-out", "hardlink-out", "device"],
)
def test_unsafe_archive_member_is_refused(tmp_path: Path, bad: tarfile.TarInfo, shown: str) -> None:
    evil_mirror = tmp_path / "mirror"
    good = member(f"{SMALL}/google_16k/textured.obj")
    write_tgz(archive_of(evil_mirror, SMALL), [(good, b"v 0 0 0\n"), (bad, b"evil")])
    cache = tmp_path / "cache"
    with pytest.raises(SourceError, match=f"{SMALL}: refusing archive member .*{re.escape(shown)}"):
        YcbSource(evil_mirror, cache).fetch(SMALL)
    assert not list(tmp_path.rglob("evil.txt"))
    assert not (cache / "ycb" / "meshes" / SMALL).exists()
    assert not list((cache / "ycb" / "archives").iterdir())


def test_truncated_cached_archive_is_fetched_again(mirror: Path, tmp_path: Path) -> None:
    source = YcbSource(mirror, tmp_path)
    first = source.fetch(SMALL)
    cached = tmp_path / "ycb" / "archives" / f"{SMALL}_google_16k.tgz"
    cached.write_bytes(cached.read_bytes()[:1000])
    calls = []
    again = source.fetch(SMALL, lambda done, total: calls.append(done))
    assert calls, "the truncated archive should have been downloaded again"
    assert sha256_file(cached) == first.provenance["archive_sha256"]
    assert again == first


@pytest.mark.parametrize("kind", ["garbage", "truncated"])
def test_corrupt_archive_from_mirror_is_refused_and_dropped(mirror: Path, tmp_path: Path, kind: str) -> None:
    bad_mirror = tmp_path / "mirror"
    good = archive_of(mirror, SMALL).read_bytes()
    archive_of(bad_mirror, SMALL).parent.mkdir(parents=True)
    archive_of(bad_mirror, SMALL).write_bytes(b"not a tarball\n" * 100 if kind == "garbage" else good[: len(good) // 2])
    with pytest.raises(SourceError, match=f"{SMALL}.*corrupt"):
        YcbSource(bad_mirror, tmp_path / "cache").fetch(SMALL)
    assert not list((tmp_path / "cache" / "ycb" / "archives").iterdir())


def test_concurrent_fetches_of_different_objects(mirror: Path, tmp_path: Path) -> None:
    source = YcbSource(mirror, tmp_path)
    with ThreadPoolExecutor(2) as pool:
        specs = list(pool.map(source.fetch, [SMALL, OTHER]))
    assert [s.object_id for s in specs] == [SMALL, OTHER]
    assert all(s.mesh_path.is_file() for s in specs)
    leftovers = [p.name for p in (tmp_path / "ycb").rglob(".*") if p.name != ".archive_sha256"]
    assert leftovers == []


# --- folder ------------------------------------------------------------------------------------


def test_folder_source_reads_several_formats(tmp_path: Path) -> None:
    meshes = {
        "b_box.stl": trimesh.creation.box((0.1, 0.05, 0.02)),
        "a_sphere.ply": trimesh.creation.icosphere(2, 0.04),
        "c_cyl.off": trimesh.creation.cylinder(0.03, 0.1),
        "d_capsule.obj": trimesh.creation.capsule(0.08, 0.02),
        "e_cone.glb": trimesh.creation.cone(0.03, 0.06),
        "f_upper.STL": trimesh.creation.box((0.02, 0.02, 0.02)),
    }
    for name, mesh in meshes.items():
        mesh.export(tmp_path / name, file_type=Path(name).suffix[1:].lower())
    (tmp_path / "notes.txt").write_text("not a mesh")
    (tmp_path / ".hidden.obj").write_text("")
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "inner.obj").write_text("")

    source = open_source(str(tmp_path))
    assert isinstance(source, FolderSource)
    assert [e.object_id for e in source.entries()] == ["a_sphere", "b_box", "c_cyl", "d_capsule", "e_cone", "f_upper"]
    assert all(e.available and e.mass is None for e in source.entries())
    for name in meshes:
        spec = source.fetch(Path(name).stem)
        assert spec.mesh_path == tmp_path / name
        assert spec.provenance == {"source": "folder", "path": str(tmp_path / name), "file_sha256": sha256_file(tmp_path / name)}
        assert len(trimesh.load(spec.mesh_path, force="mesh").faces) > 0
    with pytest.raises(SourceError, match="notes"):
        source.fetch("notes")


def test_folder_with_duplicate_stems_is_refused(tmp_path: Path) -> None:
    trimesh.creation.box().export(tmp_path / "mug.obj")
    trimesh.creation.box().export(tmp_path / "mug.stl")
    with pytest.raises(ConfigError, match="mug: mug.obj, mug.stl"):
        FolderSource(tmp_path)


# --- open_source -------------------------------------------------------------------------------


def test_open_source_picks_the_named_source(mirror: Path, tmp_path: Path, monkeypatch) -> None:
    assert isinstance(open_source("ycb", ycb_mirror=str(mirror), cache_dir=tmp_path), YcbSource)
    assert isinstance(open_source("primitives", cache_dir=tmp_path), PrimitivesSource)
    for source in (open_source("primitives"), open_source(str(tmp_path)), YcbSource(mirror, tmp_path)):
        assert isinstance(source, ObjectSource)
    with pytest.raises(ConfigError, match="nowhere"):
        open_source(str(tmp_path / "nowhere"))
    with pytest.raises(ConfigError, match="mirror"):
        open_source("ycb", ycb_mirror=str(tmp_path / "no-mirror"), cache_dir=tmp_path)
    monkeypatch.setenv("GOMP_DATA_CACHE", str(tmp_path / "env-cache"))
    assert default_cache_dir() == tmp_path / "env-cache"
    assert open_source("primitives").root == tmp_path / "env-cache" / "primitives"


# --- primitives --------------------------------------------------------------------------------


def test_primitives_are_watertight_real_sized_solids(tmp_path: Path) -> None:
    source = PrimitivesSource(tmp_path)
    ids = [e.object_id for e in source.entries()]
    assert len(ids) >= 12 and ids == sorted(ids)
    for object_id in ids:
        spec = source.fetch(object_id)
        assert spec.provenance["source"] == "primitives" and spec.provenance["generator"] == object_id
        mesh = trimesh.load(spec.mesh_path, force="mesh")
        assert mesh.is_watertight, object_id
        assert mesh.volume > 0, object_id
        assert 0.03 <= mesh.extents.max() <= 0.4, object_id
        assert mesh.bounds[0, 2] == pytest.approx(0.0, abs=1e-9), object_id


def test_primitives_regenerate_byte_identical(tmp_path: Path) -> None:
    first, second = PrimitivesSource(tmp_path / "a"), PrimitivesSource(tmp_path / "b")
    paths = {e.object_id: first.fetch(e.object_id).mesh_path for e in first.entries()}
    for object_id, path in paths.items():
        assert second.fetch(object_id).mesh_path.read_bytes() == path.read_bytes(), object_id
    mug = paths["mug"]
    stamp = mug.stat().st_mtime_ns
    first.fetch("mug")
    assert mug.stat().st_mtime_ns == stamp  # identical content is not rewritten
    mug.write_text("damaged")
    assert first.fetch("mug").mesh_path.read_bytes() == second.fetch("mug").mesh_path.read_bytes()
