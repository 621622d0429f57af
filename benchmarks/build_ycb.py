"""Benchmark of the full build (YCB by default): every stage, ending with the shards.

    .venv/bin/python benchmarks/build_ycb.py --mirror ../shared/ycb --out /tmp/e --workers 2
    .venv/bin/python benchmarks/build_ycb.py --mirror ../shared/ycb --out /tmp/e-analytic --grasp-sampler analytic
    .venv/bin/python benchmarks/build_ycb.py --objects primitives --out /tmp/p --grasp-sampler analytic
    .venv/bin/python benchmarks/build_ycb.py --mirror ../shared/ycb --out /tmp/e-ray --executor ray --compare /tmp/e
    .venv/bin/python benchmarks/build_ycb.py --mirror ../shared/ycb --out /tmp/e-kill --kill-after 300 --compare /tmp/e

Runs `gomp-data build --objects ycb` (after `--kill-after S` seconds the build's process group
is killed with SIGKILL and the same command is run again to completion), then the same command
once more (it must do no work), `gomp-data validate`, and reports: wall times, the per-stage
time distribution from the stage records of the run that did the work, object statuses, objects
with references and references kept, the grasps stage's success rates, every rejection and
failure with its reason, the shards' sha256, and with `--compare OTHER` whether shards and
manifest equal OTHER's, byte for byte. `--grasp-sampler` and `--grasp-candidates` pass on to the
build (by default the build's own: the shipped SE(3)-diffusion sampler, 2,000 grasps).
`--no-build` reports on an existing OUT (its rerun is still timed).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import signal
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np

from gomp_data.files import sha256_file

STAGES = ("assets", "grasps", "references", "shards")


def gomp_data(*args: str) -> list[str]:
    return [str(Path(sys.executable).with_name("gomp-data")), *args]


def timed(command: list[str], kill_after: float | None = None) -> tuple[float, int]:
    start = time.perf_counter()
    proc = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        rc = proc.wait(timeout=kill_after)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        rc = -9
    return time.perf_counter() - start, rc


def stage_times(out: Path) -> dict:
    """Per stage: how many objects ran it and the distribution of its seconds (records of the run)."""
    seconds: dict[str, list[float]] = {s: [] for s in STAGES}
    for record in out.glob("objects/*/stage-*.json"):
        r = json.loads(record.read_text())
        seconds[r["stage"]].append(r["seconds"])
    return {s: {"objects": len(v), "median_s": float(np.median(v)), "p90_s": float(np.percentile(v, 90)),
                "max_s": float(np.max(v)), "total_s": float(np.sum(v))} for s, v in seconds.items() if v}


def shard_hashes(out: Path) -> dict[str, str]:
    return {p.name: sha256_file(p) for p in sorted((out / "graspsets").glob("*.parquet"))}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--objects", default="ycb", help="ycb, primitives, or a folder of meshes")
    parser.add_argument("--mirror", default="../shared/ycb")
    parser.add_argument("--grasp-sampler")
    parser.add_argument("--grasp-candidates", type=int)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--executor", default="local")
    parser.add_argument("--kill-after", type=float)
    parser.add_argument("--compare", type=Path)
    parser.add_argument("--no-build", action="store_true")
    parser.add_argument("--report", type=Path)
    args = parser.parse_args()

    command = gomp_data("build", "--objects", args.objects, "--out", str(args.out), "--workers", str(args.workers),
                        "--executor", args.executor)
    command += ["--ycb-mirror", args.mirror] if args.objects == "ycb" else []
    command += ["--grasp-sampler", args.grasp_sampler] if args.grasp_sampler else []
    command += ["--grasp-candidates", str(args.grasp_candidates)] if args.grasp_candidates else []
    report: dict = {"machine": f"{platform.machine()}, {os.cpu_count()} cores", "command": " ".join(command[1:])}
    if not args.no_build:
        if args.kill_after:
            seconds, rc = timed(command, args.kill_after)
            report["killed"] = {"after_s": seconds, "rc": rc,
                                "objects_with_shard_rows": len(list(args.out.glob("objects/*/stage-shards.json")))}
        report["wall_s"], report["rc"] = timed(command)
    report["stages"] = stage_times(args.out)
    report["rerun_s"], report["rerun_rc"] = timed(command)
    report["validate_rc"] = subprocess.run(gomp_data("validate", str(args.out)), capture_output=True).returncode
    manifest = json.loads((args.out / "manifest.json").read_text())
    report["statuses"] = dict(Counter(o["status"] for o in manifest["objects"].values()))
    ok = [o for o in manifest["objects"].values() if o["status"] == "ok"]
    graded = [o for o in manifest["objects"].values() if "success_rate" in o]
    report["objects_with_references"] = len(ok)
    report["references_kept"] = sum(o["references"] for o in ok)
    report["grasp_success_rate_mean"] = float(np.mean([o["success_rate"] for o in graded])) if graded else None
    report["grasp_successes_total"] = sum(o["successes"] for o in graded)
    report["without_references"] = {i: f"{o['stage']}: {o['error']['message']}" for i, o in manifest["objects"].items()
                                    if o["status"] in ("rejected", "failed")}
    report["shards"] = shard_hashes(args.out)
    if args.compare:
        report["same_shards_as"] = {"other": str(args.compare), "equal": shard_hashes(args.compare) == report["shards"],
                                    "manifest_equal": (args.compare / "manifest.json").read_bytes()
                                    == (args.out / "manifest.json").read_bytes()}
    print(json.dumps(report, indent=2))
    if args.report:
        args.report.write_text(json.dumps(report, indent=2) + "\n")


if __name__ == "__main__":
    main()
