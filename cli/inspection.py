"""`gomp-data inspect` and `gomp-data validate`: what a build holds, and whether it is sound."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Optional

import numpy as np
import typer
from rich.markup import escape
from rich.table import Table

from gomp_data.cli.console import EXIT_FAILED, console, err_console, open_sets, usage_error


def _overview(manifest: dict) -> list[dict]:
    return [{"object_id": i, **entry} for i, entry in manifest["objects"].items()]


def _print_overview(manifest: dict) -> None:
    totals = manifest["totals"]
    table = Table(title=f"{totals['in_shards']} of {totals['objects']} objects in {len(manifest['shards'])} shards")
    for col in ("object", "status", "references", "grasp sampler", "grasps", "success rate"):
        table.add_column(col)
    colour = {"ok": "green", "rejected": "yellow", "failed": "red", "unavailable": "dim"}
    reasons = []
    for row in _overview(manifest):
        rate = row.get("success_rate")
        table.add_row(row["object_id"], f"[{colour[row['status']]}]{row['status']}", str(row.get("references", "")),
                      row.get("grasp_sampler", ""), str(row.get("grasps", "")), "" if rate is None else f"{rate:.2f}")
        reason = row.get("reason") or (f"in {row['stage']}: {row['error']['message']}" if "error" in row else "")
        if reason:
            reasons.append(f"[{colour[row['status']]}]{row['status']}[/] {row['object_id']} {escape(reason)}")
    console.print(table)
    for line in reasons:  # below the table, whole: a sentence does not fit a column
        console.print(line)
    counts = ", ".join(f"{k} {totals[k]}" for k in ("ok", "rejected", "failed", "unavailable"))
    console.print(f"{counts}; schema {manifest['schema_version']}, code {manifest['code_version']}, seed {manifest['build']['seed']}")


def _object_details(sets, object_id: str) -> dict:
    """What one object holds: its manifest entry and, when it has a row, the row's contents."""
    entry = sets.manifest["objects"].get(object_id)
    if entry is None:
        raise usage_error(f"{object_id} is not in this build")
    details = {"object_id": object_id, **entry}
    if entry["status"] != "ok":
        return details
    r = sets.record(object_id)

    def rounded(x, digits: int = 4):
        return np.round(np.asarray(x, dtype=np.float64), digits).tolist()

    extent = r["bbox_max"] - r["bbox_min"]
    details |= {
        "source": r["source"], "provenance": json.loads(r["provenance"]), "mass_kg": rounded(r["mass"]),
        "mass_source": r["mass_source"], "scale": rounded(r["scale"], 6), "bbox_extent_m": rounded(extent),
        "hulls": len(r["hulls"]), "grasp_sampler": r["grasp_sampler"],
        "grasp_score_mean": rounded(r["grasp_score"].mean() if r["grasp_score"].size else 0.0),
        "files": {"object_xml": r["object_xml"], "object_usd": r["object_usd"], "mesh_obj": r["mesh_obj"]},
        "references_detail": [
            {"position_m": rounded(T[:3, 3]), "up_axis_in_object": rounded(T[2, :3], 3),
             "settling_drift_mm": rounded(d * 1000, 2), "settling_turn_deg": rounded(np.degrees(a), 2),
             "grasp_height_m": rounded(G[2, 3])}
            for T, G, d, a in zip(r["ref_T_world_obj"], r["ref_T_world_grasp"], r["ref_drift_m"], r["ref_drift_rad"])
        ],
    }
    return details


def _print_object(details: dict) -> None:
    table = Table(title=details["object_id"], show_header=False)
    for key, value in details.items():
        if key not in ("object_id", "references_detail"):
            table.add_row(key, json.dumps(value) if isinstance(value, (dict, list)) else str(value))
    console.print(table)
    if details.get("references_detail"):
        refs = Table(title="references (world frame; up axis = world z in object coordinates)")
        for col in ("#", "position (m)", "up axis in object", "drift (mm)", "turn (°)", "grasp z (m)"):
            refs.add_column(col)
        for i, ref in enumerate(details["references_detail"]):
            refs.add_row(str(i), str(ref["position_m"]), str(ref["up_axis_in_object"]), f"{ref['settling_drift_mm']:.2f}",
                         f"{ref['settling_turn_deg']:.2f}", f"{ref['grasp_height_m']:.4f}")
        console.print(refs)


def _render(sets, folder: Path) -> None:
    from gomp_data.render import render_object, render_summary

    render_summary(sets.manifest, folder / "summary.png")
    for record in sets:
        render_object(record, sets, folder / f"{record['object_id']}.png")
        console.print(f"{record['object_id']}: {folder / (record['object_id'] + '.png')}")
    console.print(f"summary: {folder / 'summary.png'}")


def _compare(sets, out: str, other: str) -> dict:
    """Per object built in both, the two grasp sources' yields and coverage (`grasps.compare`)."""
    from gomp_data.grasps.compare import compare_object, medians, stage_seconds

    theirs = open_sets(other)
    common = sorted(i for i, e in sets.manifest["objects"].items()
                    if e["status"] == "ok" and theirs.manifest["objects"].get(i, {}).get("status") == "ok")
    if not common:
        raise usage_error(f"--against {other}: no object is built in both")
    source = lambda m, i: m["objects"][i]["grasp_sampler"]  # noqa: E731
    common = [i for i in common if source(sets.manifest, i) != source(theirs.manifest, i)]
    if not common:
        raise usage_error(f"--against {other}: both builds' grasps come from one source; compare a build of the other source")
    rows = [compare_object(i, (sets.record(i), stage_seconds(out, i)), (theirs.record(i), stage_seconds(other, i)))
            for i in common]
    return {"builds": [out, other], "objects": rows, "median": medians(rows)}


def _print_comparison(report: dict) -> None:
    rows = report["objects"]
    sources = [k for k, v in rows[0].items() if isinstance(v, dict)]
    covers = [k for k in rows[0] if k.startswith("coverage_of_")]
    table = Table(title=f"grasp sources on {len(rows)} objects built in both")
    table.add_column("object")
    for name in sources:
        for col in ("successes", "stage s", "successes/s"):
            table.add_column(f"{name} {col}")
    for key in covers:
        table.add_column(key.removeprefix("coverage_of_").replace("_by_", " covered by "))

    def cell(v, fmt: str) -> str:
        return "—" if v is None else format(v, fmt)

    for r in rows + [{"object_id": "median", **report["median"]}]:
        cells = [r["object_id"]]
        for name in sources:
            cells += [cell(r[name]["successes"], ".0f"), cell(r[name]["stage_seconds"], ".1f"), cell(r[name]["successes_per_second"], ".1f")]
        table.add_row(*cells, *(cell(r[k], ".2f") for k in covers))
    console.print(table)
    console.print("stage s: the grasps stage's wall time (proposals, collision check, trials), known for local builds; "
                  "coverage: the share of one source's successful grasps within 2 cm and 30° of one of the other's")


def inspect(
    out: str = typer.Argument(..., help="A build folder or fsspec URL."),
    object_id: Optional[str] = typer.Option(None, "--object", help="Show one object's details."),
    as_json: bool = typer.Option(False, "--json", help="Machine-readable output."),
    render: Optional[Path] = typer.Option(None, "--render", help="Write one PNG per object and summary.png here."),
    against: Optional[str] = typer.Option(None, "--against", help="Another build of the same objects with the other grasp "
                                          "source: per object, each source's successful grasps per second and its "
                                          "coverage of the other's successes (instead of the overview, --object or --render)."),
) -> None:
    """What a build holds: objects, references, grasps, success rates and failures."""
    sets = open_sets(out)
    if against is not None:
        report = _compare(sets, out, against)
        typer.echo(json.dumps(report, indent=2)) if as_json else _print_comparison(report)
        return
    if render is not None:
        _render(sets, render)
        return
    if object_id is not None:
        details = _object_details(sets, object_id)
        typer.echo(json.dumps(details, indent=2)) if as_json else _print_object(details)
        return
    if as_json:
        typer.echo(json.dumps({"totals": sets.manifest["totals"], "objects": _overview(sets.manifest)}, indent=2))
    else:
        _print_overview(sets.manifest)


def validate(out: str = typer.Argument(..., help="A build folder or fsspec URL.")) -> None:
    """Check checksums, schema and invariants; exit 1 naming every problem found."""
    from gomp_data.shards.validate import validate as find_problems

    open_sets(out)
    problems = find_problems(out)
    for problem in problems:
        err_console.print(f"[red]problem:[/] {escape(problem)}")
    if problems:
        err_console.print(f"{len(problems)} problem{'s' if len(problems) != 1 else ''} in {out}")
        raise typer.Exit(EXIT_FAILED)
    console.print(f"{out}: valid")
