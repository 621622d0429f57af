"""The baselines and ablations of the paper's Tables 1 and 3, in simulation (issue 19, item 4):
every row a teacher trained with the same budget, seeds and starts, evaluated the same way.

    .venv/bin/python benchmarks/ablations.py --graspsets OUT --out DIR [--objects a,b] [--iterations K] [--envs N]
        [--starts non-graspable|perturbed|mixed] [--perturbation P] [--references G] [--episodes E] [--oracle-episodes E2]
        [--rows r1,r2] [--schedule adaptive|fixed]

Rows (`ROWS`): GOMP (every reference, the soft minimum and the anchor); the goal-conditioned
pose-reaching teacher (CORN/DyWA's objective: one reference drawn at each reset, the actor told
it), scored at its own target, and the same policy as the multi-reference oracle (each start tried
against every reference in turn, the best kept); the nearest-reference oracle (the target at every
step the reference nearest the object); G = 1, 3, 5 and 20 references (the first by the build's
order; a build with `--num-references 20` holds 20, and `--references 10` keeps the paper's G for
every other row); the hard minimum (τ = 0); no anchor (λ = 0). Every row starts from the same
poses, chosen against all the build's references (`EnvConfig.references`).
Each row's policy is evaluated from the starts it trained on, at the paper's at-rest speeds, on its
training objects (seen) and on `--unseen` objects. DIR gets one run folder per row, `table.json`
and `table.png` (success per row, seen and unseen). Rows already trained to K iterations in DIR are
evaluated again without training, and a row run again replaces its entry in `table.json`, so a
stopped table resumes and `--rows` can redo one row.
"""

from __future__ import annotations

import argparse
import json
from collections import Counter
from pathlib import Path

import numpy as np

from gomp.runners.teacher import TeacherConfig, latest_checkpoint, read_policy, train
from gomp.runners.teacher_eval import EvalConfig, evaluate
from gomp_data.shards import open as open_sets

ROWS = {
    "gomp": {},
    "goal": {"objective": "goal"},
    "nearest-oracle": {"objective": "nearest"},
    "G=1": {"references": 1},
    "G=3": {"references": 3},
    "G=5": {"references": 5},
    "G=20": {"references": 20},
    "hard-min": {"tau": 0.0},
    "no-anchor": {"lam": 0.0},
}
"""Each trained row's environment settings beside the shared ones."""


def trained(sets, folder: Path, config: TeacherConfig, objects: list[str], env: dict) -> dict:
    """The row's policy, trained to `config.iterations` in `folder` (resumed where a run stopped)."""
    done = latest_checkpoint(folder) if folder.is_dir() else None
    if done is None or int(done.stem.split("_")[1]) < config.iterations - 1:
        train(sets, folder, config, resume=done is not None,
              objects=objects, **env)
    return read_policy(folder / "teacher.pt")


def scored(policy: dict, sets, objects: list[str], episodes: int, seed: int, env: dict) -> dict:
    report, _ = evaluate(policy, sets, objects, EvalConfig(episodes=episodes, seed=seed), **env)
    return {k: report[k] for k in ("overall", "seen", "unseen", "objects")}


def multi_reference_oracle(policy: dict, sets, objects: list[str], episodes: int, seed: int, env: dict) -> dict:
    """The goal policy tried at each start against every reference, the start counted a success
    where any target succeeded. One environment per object, so that its k-th episode starts from
    the same pose with the same physics whichever target it has (the reset's draws come in order)."""
    seen, rows = set(policy["training_objects"]), {}
    for object_id in objects:
        refs = len(sets.record(object_id)["ref_T_world_obj"][:policy["env"].get("references")])
        best: dict[int, bool] = {}
        unstable = 0
        for goal in range(refs):
            report, _ = evaluate(policy, sets, [object_id], EvalConfig(episodes=episodes, envs_per_object=1, seed=seed),
                                 **(env | {"goal_index": goal}))
            unstable += len(report["unstable_episodes"])
            for k, e in enumerate(report["episodes"]):  # one environment: in the order its starts came
                best[k] = best.get(k, False) or e["success"]
        rows[object_id] = {"episodes": len(best), "success_rate": float(np.mean(list(best.values()))) if best else None,
                           "seen": object_id in seen, "unstable": unstable}
        # `unstable`: episodes MuJoCo found unstable, over all targets. The report sets them apart, so
        # after one the k-th episode of that target no longer has the k-th start: 0, every start lined up.
    def pooled(ids):
        n = sum(rows[o]["episodes"] for o in ids)
        return {"episodes": n, "success_rate": sum(rows[o]["success_rate"] * rows[o]["episodes"] for o in ids) / n if n else None}
    return {"overall": pooled(list(rows)), "seen": pooled([o for o in rows if rows[o]["seen"]]),
            "unseen": pooled([o for o in rows if not rows[o]["seen"]]), "objects": rows}


def plot(table: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(table)
    fig, ax = plt.subplots(figsize=(1.0 + 0.9 * len(names), 3.6), dpi=90)
    for offset, side in ((-0.2, "seen"), (0.2, "unseen")):
        values = [100 * (table[n][side]["success_rate"] or 0.0) for n in names]
        ax.bar(np.arange(len(names)) + offset, values, width=0.4, label=side)
    ax.set_xticks(np.arange(len(names)), names, rotation=30, ha="right", fontsize=8)
    ax.set_ylabel("success (%)")
    ax.legend(fontsize=8)
    ax.set_title("baselines and ablations, same budget and starts", fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--graspsets", required=True)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--objects", help="training objects (default: the build's training split)")
    parser.add_argument("--unseen", default="", help="objects evaluated beside them")
    parser.add_argument("--iterations", type=int, default=300)
    parser.add_argument("--envs", type=int, default=64)
    parser.add_argument("--starts", default="perturbed")
    parser.add_argument("--perturbation", type=float, default=0.3)
    parser.add_argument("--references", type=int, help="G of every row but the G rows (default: all the build's)")
    parser.add_argument("--episodes", type=int, default=20, help="evaluation episodes per object")
    parser.add_argument("--oracle-episodes", type=int, default=5, help="the multi-reference oracle's, per object and reference")
    parser.add_argument("--rows", default=",".join(list(ROWS) + ["multi-reference-oracle"]))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--schedule", default=TeacherConfig.schedule, help="PPO's learning-rate schedule: adaptive or fixed")
    args = parser.parse_args()
    sets = open_sets(args.graspsets)
    objects = args.objects.split(",") if args.objects else [i for i in sets.split().side("training") if i in sets.object_ids]
    evaluated = objects + [o for o in args.unseen.split(",") if o]
    shared = {"starts": args.starts, "perturbation": args.perturbation, "references": args.references}
    wanted = args.rows.split(",")
    saved = args.out / "table.json"
    table = json.loads(saved.read_text())["rows"] if saved.exists() else {}  # rows run again replace theirs
    for name in wanted:
        row = "goal" if name == "multi-reference-oracle" else name
        env = shared | ROWS[row]
        config = TeacherConfig(envs=args.envs, iterations=args.iterations, seed=args.seed, schedule=args.schedule)
        policy = trained(sets, args.out / row, config, objects, env)
        scoring = {k: v for k, v in env.items() if k in ("starts", "perturbation")}  # the rest the policy file carries
        table[name] = (multi_reference_oracle(policy, sets, evaluated, args.oracle_episodes, args.seed, scoring)
                       if name == "multi-reference-oracle" else scored(policy, sets, evaluated, args.episodes, args.seed, scoring))
        print(f"{name}: seen {table[name]['seen']['success_rate']}, unseen {table[name]['unseen']['success_rate']}", flush=True)
        settings = vars(args) | {"out": str(args.out), "objects": objects, "evaluated": evaluated}
        saved.write_text(json.dumps({"settings": settings, "rows": table}, indent=1) + "\n")  # each row as it ends
    plot(table, args.out / "table.png")
    counts = Counter(len(sets.record(o)["ref_T_world_obj"]) for o in evaluated)
    print(f"references per object: {dict(counts)}; table: {args.out / 'table.json'}, {args.out / 'table.png'}")


if __name__ == "__main__":
    main()
