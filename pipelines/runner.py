"""Run stage chains per object: cached by content keys, failures recorded, resumable after a kill.

Layout under OUT/objects/<object_id>/: one artifact folder per stage and its record
`stage-<name>.json`. The record is written last, after the artifact folder has been renamed
into place, so a build killed at any moment leaves either a complete, recorded stage or one that
the next build redoes.
"""

from __future__ import annotations

import json
import os
import shutil
import time
import traceback
from collections.abc import Callable, Iterable, Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path

from gomp_data import __version__
from gomp_data.datasets import ObjectSource, ObjectSpec
from gomp_data.errors import ConfigError, GompDataError, ObjectUnavailable, Rejected, SourceError
from gomp_data.files import atomic_write_json, canonical_json, replace_dir, sha256_bytes, sha256_file
from gomp_data.seeds import derive_seed
from gomp_data.splits import update_split

from gomp_data.shards.writer import Row

from .executors import Executor
from .graspsets import write_graspsets
from .lock import BuildLock
from .stage import StageContext, cache_key
from .stages import STAGES

RECORD_SCHEMA = 1


@dataclass
class StageOutcome:
    stage: str
    status: str
    """done (ran now), cached (record matched), failed, rejected (see errors.Rejected), or blocked
    (a required stage failed or rejected the object)."""
    seconds: float = 0.0
    error: dict | None = None
    summary: dict = field(default_factory=dict)


@dataclass
class ObjectOutcome:
    object_id: str
    stages: list[StageOutcome]

    @property
    def ok(self) -> bool:
        return all(s.status in ("done", "cached") for s in self.stages)

    @property
    def failed(self) -> bool:
        """An error, as opposed to a rejection: what makes the build exit 1."""
        return any(s.status == "failed" for s in self.stages)

    @property
    def stopped_at(self) -> StageOutcome | None:
        """The stage that failed or rejected the object, if any."""
        return next((s for s in self.stages if s.status in ("failed", "rejected")), None)

    @property
    def seconds(self) -> float:
        return sum(s.seconds for s in self.stages)

    def to_dict(self) -> dict:
        return {"object_id": self.object_id, "ok": self.ok, "stages": [asdict(s) for s in self.stages]}


@dataclass(frozen=True)
class BuildConfig:
    out: Path
    stages: tuple[str, ...]
    params: dict[str, dict]
    seed: int = 0
    retry_failed: bool = False
    objects_per_shard: int = 64


def resolve_stages(names: Iterable[str]) -> tuple[str, ...]:
    """The named stages plus everything they require, in pipeline order."""
    wanted: set[str] = set()

    def add(name: str) -> None:
        if name not in STAGES:
            raise ConfigError(f"unknown stage {name!r}; known: {', '.join(STAGES)}")
        wanted.add(name)
        for dep in STAGES[name].requires:
            add(dep)

    for name in names:
        add(name)
    return tuple(n for n in STAGES if n in wanted)


def object_dir(out: Path, object_id: str) -> Path:
    return Path(out) / "objects" / object_id


def record_path(out: Path, object_id: str, stage: str) -> Path:
    return object_dir(out, object_id) / f"stage-{stage}.json"


def read_record(path: Path) -> dict | None:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def _file_table(folder: Path) -> dict[str, list]:
    """relative path -> [size, sha256] of every artifact file, for cheap checks and validation."""
    return {
        p.relative_to(folder).as_posix(): [p.stat().st_size, sha256_file(p)]
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def _artifacts_intact(folder: Path, files: dict[str, list]) -> bool:
    """Every recorded file still there with its size; a full hash check is `validate`'s job."""
    try:
        return all((folder / rel).stat().st_size == size for rel, (size, _) in files.items())
    except OSError:
        return False


def source_key(spec: ObjectSpec) -> str:
    """What the first stage's output depends on from the source: mesh bytes and known mass."""
    return sha256_bytes(canonical_json({"mesh": sha256_file(spec.mesh_path), "mass": spec.mass}).encode())


def _error(e: BaseException) -> dict:
    err = {"type": type(e).__name__, "message": str(e)}
    if not isinstance(e, GompDataError):
        err["traceback"] = traceback.format_exc(limit=8)
    return err


def _run_stage(spec: ObjectSpec, name: str, config: BuildConfig, key: str, seed: int, inputs: dict[str, Path]) -> StageOutcome:
    obj = object_dir(config.out, spec.object_id)
    for stale in obj.glob(f".staging-{name}-*"):
        shutil.rmtree(stale, ignore_errors=True)
    staging = obj / f".staging-{name}-{os.getpid()}"
    staging.mkdir(parents=True)
    start, record = time.perf_counter(), {}
    try:
        summary = STAGES[name].run(StageContext(spec, staging, inputs, config.params.get(name, {}), seed))
        replace_dir(staging, obj / name)
        outcome = StageOutcome(name, "done", time.perf_counter() - start, summary=summary)
        record["files"] = _file_table(obj / name)
    except Exception as e:  # every failure is recorded; the build goes on with other objects
        shutil.rmtree(staging, ignore_errors=True)
        status = "rejected" if isinstance(e, Rejected) else "failed"
        outcome = StageOutcome(name, status, time.perf_counter() - start, error=_error(e))
    record.update(
        {
            "schema": RECORD_SCHEMA,
            "object_id": spec.object_id,
            "stage": name,
            "version": STAGES[name].version,
            "cache_key": key,
            "params": config.params.get(name, {}),
            "seed": seed,
            "inputs": sorted(inputs),
            "outcome": "ok" if outcome.status == "done" else outcome.status,
            "error": outcome.error,
            "seconds": outcome.seconds,
            "summary": outcome.summary,
            "code_version": __version__,
            "library_versions": library_versions(),
            "source": spec.provenance,
        }
    )
    atomic_write_json(record_path(config.out, spec.object_id, name), record)
    return outcome


def _reusable(spec: ObjectSpec, config: BuildConfig, name: str, keys: dict) -> tuple[str, int, dict | None]:
    """A stage's cache key and seed, and its record when that record can stand for running it."""
    stage = STAGES[name]
    upstream = {dep: keys[dep] for dep in (stage.requires or ("source",))}
    seed = derive_seed(config.seed, spec.object_id, name)
    key = cache_key(stage, config.params.get(name, {}), seed, upstream)
    record = read_record(record_path(config.out, spec.object_id, name))
    folder = object_dir(config.out, spec.object_id) / name
    reuse = (
        record is not None
        and record.get("cache_key") == key
        and (
            (record["outcome"] == "ok" and _artifacts_intact(folder, record.get("files", {})))
            or record["outcome"] == "rejected"
            or (record["outcome"] == "failed" and not config.retry_failed)
        )
    )
    return key, seed, record if reuse else None


def run_object(spec: ObjectSpec, config: BuildConfig, cached_only: bool = False) -> ObjectOutcome | None:
    """Run (or reuse) every configured stage for one object; never raises for a bad object.

    With `cached_only`, return None instead of running a stage: the driver asks this first, so
    that a rerun with nothing changed settles every object from its records and gives the executor
    no work (a local pool then starts no process; Ray is still started)."""
    outcomes: list[StageOutcome] = []
    keys = {"source": source_key(spec)}
    for name in config.stages:
        stage = STAGES[name]
        if any(keys.get(dep) is None for dep in stage.requires):
            outcomes.append(StageOutcome(name, "blocked", error={"type": "Blocked", "message": "a required stage did not succeed"}))
            keys[name] = None
            continue
        key, seed, record = _reusable(spec, config, name, keys)
        if record is not None:
            status = "cached" if record["outcome"] == "ok" else record["outcome"]
            outcome = StageOutcome(name, status, 0.0, error=record.get("error"), summary=record.get("summary", {}))
        elif cached_only:
            return None
        else:
            inputs = {dep: object_dir(config.out, spec.object_id) / dep for dep in stage.requires}
            outcome = _run_stage(spec, name, config, key, seed, inputs)
        outcomes.append(outcome)
        keys[name] = key if outcome.status in ("done", "cached") else None
    return ObjectOutcome(spec.object_id, outcomes)


def library_versions() -> dict[str, str]:
    from importlib.metadata import PackageNotFoundError, version

    names = ("numpy", "trimesh", "manifold3d", "coacd", "mujoco", "usd-core", "scipy", "pyarrow", "python-fcl", "embreex")
    found = {}
    for name in names:
        try:
            found[name] = version(name)
        except PackageNotFoundError:
            found[name] = "missing"
    return found


Event = Callable[..., None]


@dataclass
class SettledInDriver:
    """What the driver learns about objects that reach no worker: settled from their records,
    failed to fetch, or unavailable on the server."""

    outcomes: list[ObjectOutcome] = field(default_factory=list)
    unavailable: dict[str, str] = field(default_factory=dict)


def to_run(source: ObjectSource, entries: list, config: BuildConfig, settled: SettledInDriver, emit: Event) -> Iterator[ObjectSpec]:
    """Fetch each available entry and yield the objects with a stage to run; the others go into
    `settled` as they are met (a generator, so fetching overlaps with the workers)."""
    for entry in entries:
        if not entry.available:
            continue
        report = lambda done, total, i=entry.object_id: emit("download", object_id=i, done=done, total=total)  # noqa: E731
        try:
            spec = source.fetch(entry.object_id, progress=report)
        except ObjectUnavailable as e:
            settled.unavailable[entry.object_id] = str(e)
            emit("unavailable", object_id=entry.object_id, reason=str(e))
            continue
        except SourceError as e:
            outcome = ObjectOutcome(entry.object_id, [StageOutcome("fetch", "failed", error=_error(e))])
        else:
            outcome = run_object(spec, config, cached_only=True)
            if outcome is None:
                yield spec
                continue
        settled.outcomes.append(outcome)
        emit("object", outcome=outcome)


def build(
    source: ObjectSource,
    config: BuildConfig,
    executor: Executor,
    only: Iterable[str] | None = None,
    on_event: Event | None = None,
) -> list[ObjectOutcome]:
    """Build every available object of `source` (or those in `only`) under the build lock.

    The objects join the build's split first (`gomp_data.splits`, beside `build.json`). Objects
    are fetched in the driver (downloads report progress) and handed to the executor as they
    arrive; an object whose fetch fails is recorded as failed in the `fetch` stage, one the
    server or mirror does not have is reported as unavailable and is not a failure. When the
    `shards` stage is built, the shards and the manifest are written last.
    """
    emit = on_event or (lambda *a, **k: None)
    entries = source.entries()
    if only:
        known = {e.object_id: e for e in entries}
        unknown = [i for i in only if i not in known]
        if unknown:
            raise ConfigError(f"--only names objects not in {source.name}: {', '.join(unknown)}")
        entries = [known[i] for i in only]
    with BuildLock(config.out):
        atomic_write_json(Path(config.out) / "build.json", build_record(source, config))
        update_split(config.out, [e.object_id for e in entries if e.available], config.seed,
                     {e.object_id: e.family for e in entries if e.family})
        emit("start", total=sum(e.available for e in entries), unavailable=[e for e in entries if not e.available])
        settled = SettledInDriver(unavailable={e.object_id: e.reason for e in entries if not e.available})
        ran = []
        for outcome in executor.map_unordered(run_object, to_run(source, entries, config, settled, emit), config):
            ran.append(outcome)
            emit("object", outcome=outcome)
        outcomes = sorted(settled.outcomes + ran, key=lambda o: o.object_id)
        if "shards" in config.stages:
            rows = [Row(o.object_id, object_dir(config.out, o.object_id) / "shards",
                        read_record(record_path(config.out, o.object_id, "shards"))["cache_key"]) for o in outcomes if o.ok]
            emit("shards", rows=len(rows))
            write_graspsets(config.out, build_record(source, config), outcomes, settled.unavailable, rows,
                            config.objects_per_shard, library_versions())
    return outcomes


def build_record(source: ObjectSource, config: BuildConfig) -> dict:
    return {
        "source": source.name,
        "stages": list(config.stages),
        "params": config.params,
        "seed": config.seed,
        "code_version": __version__,
    }
