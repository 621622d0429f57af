"""A student beside the teacher it was distilled from (issue 19): the paper's Tables 1 and 2 in one run.

    .venv/bin/python benchmarks/student_vs_teacher.py --student SDIR/student.pt [--teacher CKPT] [--graspsets OUT]
        [--episodes 20] [--starts perturbed --perturbation 0.3] [--arm-occlusion on|off] [--json FILE]

On every object of the build with references, from the same starts and seed: the teacher and the
student evaluated as the teacher is (Table 1: episodes end at a success, success within 5 cm and
15° of a reference at the paper's at-rest speeds), then the student's closed loop with its own
stopping rule (Table 2: manipulation success at the stop, the grasp tried there, total, and the
direct grasp from the first view). Objects are grouped by what each part saw: the teacher's
training objects (seen), the rest of the build's training split, the validation split (where the
student's ε and K were chosen) and the test split (neither). The student's cameras see the arm as
they did in its training unless `--arm-occlusion` says otherwise.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from gomp.runners.student_eval import LoopConfig, evaluate as closed_loop, evaluate_manipulation, read_student
from gomp.runners.teacher import read_policy
from gomp.runners.teacher_eval import EvalConfig, evaluate
from gomp_data.shards import open as open_sets


def pooled(objects: dict, ids: list[str], keys: tuple[str, ...]) -> dict:
    """The per-object rates of `keys` pooled over the objects `ids`, each weighted by the episodes
    it is a rate of: all, the stopped ones (grasp after a stop), the successes (the times)."""
    def weight(row: dict, key: str) -> float:
        if key == "grasp_success_after_stop":
            return row["stopped"]
        if key == "average_time_s":
            return row["episodes"] * row.get("total_success_rate", row["success_rate"])
        return row["episodes"]

    out = {"episodes": sum(objects[o]["episodes"] for o in ids)}
    for k in keys:
        have = [(objects[o][k], weight(objects[o], k)) for o in ids if objects[o][k] is not None]
        out[k] = sum(v * w for v, w in have) / sum(w for _, w in have) if have and sum(w for _, w in have) else None
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--student", type=Path, required=True)
    parser.add_argument("--teacher", type=Path, help="the teacher the student was distilled from (its row left out without it)")
    parser.add_argument("--graspsets", help="default: the student's build")
    parser.add_argument("--episodes", type=int, default=20, help="per object")
    parser.add_argument("--starts", default="non-graspable")
    parser.add_argument("--perturbation", type=float, default=1.0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--arm-occlusion", choices=("on", "off"), help="default: as the student trained")
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    student = read_student(args.student)
    sets = open_sets(args.graspsets or student["graspsets"])
    objects = list(sets.object_ids)
    env = {"starts": args.starts, "perturbation": args.perturbation} | (
        {} if args.arm_occlusion is None else {"arm_occlusion": args.arm_occlusion == "on"})
    config = EvalConfig(episodes=args.episodes, seed=args.seed)
    runs = {"student, as the teacher": evaluate_manipulation(student, sets, objects, config, **env)[0],
            "student, closed loop": closed_loop(student, sets, objects, LoopConfig(episodes=args.episodes, seed=args.seed), **env)}
    if args.teacher:
        runs = {"teacher": evaluate(read_policy(args.teacher), sets, objects, config, **env)[0]} | runs
    split, seen = sets.split(), set(student["training_objects"])
    groups = {"seen": sorted(seen), "training split, not trained on": [o for o in split.side("training") if o not in seen],
              "validation (ε, K chosen here)": list(split.side("validation")), "test": list(split.side("test"))}
    table = {}
    for name, report in runs.items():
        keys = ("success_rate", "average_time_s") + (("grasp_success_after_stop", "total_success_rate",
                                                     "direct_grasp_success_rate") if "closed" in name else ())
        table[name] = {g: pooled(report["objects"], [o for o in ids if o in report["objects"]], keys) for g, ids in groups.items()}
        for g, row in table[name].items():
            print(f"{name:26s} {g:32s} " + "  ".join(f"{k} {'—' if v is None else f'{v:.3f}'}" for k, v in row.items()), flush=True)
    if args.json:
        args.json.write_text(json.dumps({"settings": {k: str(v) for k, v in vars(args).items()},
                                         "epsilon": runs["student, closed loop"]["epsilon"],
                                         "window": runs["student, closed loop"]["window"], "table": table,
                                         "reports": {k: {x: r[x] for x in ("overall", "objects")} for k, r in runs.items()}},
                                        indent=1) + "\n")


if __name__ == "__main__":
    main()
