"""The `gomp` command: training on graspable sets and evaluating what it trained. Exit codes: 0 done, 2 a usage error."""

from pathlib import Path

import typer

from gomp_data.cli.console import console, figures_table, open_sets, progress, usage_error, warn

app = typer.Typer(help="Train on graspable sets built by gomp-data.", no_args_is_help=True, add_completion=False)


TASKS = ("field", "teacher", "student")


def _check_task(task: str, allowed: tuple[str, ...] = TASKS) -> None:
    if task not in allowed:
        raise usage_error(f"--task {task!r}: choose one of {', '.join(allowed)}")


@app.command()
def version() -> None:
    """Print the package version."""
    from gomp_data import __version__

    typer.echo(__version__)


@app.command()
def train(
    graspsets: str = typer.Option(..., "--graspsets", help="A build folder or fsspec URL (file://, http(s)://, s3://, ...)."),
    task: str = typer.Option("field", "--task", help="field: the graspability-field network; teacher: the PPO teacher; "
                                                     "student: the recurrent student, distilled from --teacher."),
    out: Path = typer.Option(..., "--out", help="field: checkpoint file (.pt), its loss plot beside it; teacher: a folder."),
    epochs: int = typer.Option(30, "--epochs", min=1, help="field: epochs."),
    states: int = typer.Option(200, "--states", min=2, help="field: states per object."),
    envs: int = typer.Option(64, "--envs", min=1, help="teacher: parallel environments."),
    ppo_epochs: int = typer.Option(8, "--ppo-epochs", min=1,
                                   help="teacher: PPO's passes over each rollout (the paper's 8; 2 at --envs 128 ran 2.6 "
                                        "times the samples a second here, BENCHMARKS.md issue 18 check Y)."),
    iterations: int = typer.Option(5500, "--iterations", min=1, help="teacher: PPO iterations in all (with --resume too)."),
    velocity_start: int = typer.Option(2000, "--velocity-start", min=0,
                                       help="teacher: the iteration the at-rest speeds start to tighten at (the velocity curriculum)."),
    action_start: int = typer.Option(4000, "--action-start", min=0,
                                     help="teacher: the iteration the action scale starts to shrink at (the action-scale stage)."),
    ramp: int = typer.Option(500, "--ramp", min=0,
                             help="teacher: iterations each curriculum takes; 0: a step (with both starts 0, the final stage from the first iteration)."),
    entropy_coef: float = typer.Option(0.01, "--entropy-coef", min=0.0,
                                       help="teacher: PPO's entropy bonus (the paper's 0; 0.01 keeps a fresh actor's std from collapsing)."),
    critic_warmup: int = typer.Option(0, "--critic-warmup", min=0,
                                      help="teacher: iterations at the start in which only the critic learns (for --init)."),
    init: Path = typer.Option(None, "--init", exists=True, dir_okay=False,
                              help="teacher: start the actor from this policy (a teacher.pt or model_<it>.pt): fine-tuning, "
                                   "or PPO from a cloned actor (benchmarks/warm_start.py); the critic starts fresh."),
    objects: str = typer.Option(None, "--objects", help="teacher: comma-separated object ids; default the training split."),
    resume: bool = typer.Option(False, "--resume", help="teacher: continue from the newest checkpoint in --out, with the run's own settings (only --iterations changes)."),
    robot: Path = typer.Option(None, "--robot", exists=True, dir_okay=False,
                               help="teacher: a Panda MJCF in place of the project's arm (e.g. MuJoCo Menagerie's panda.xml)."),
    robot_site: str = typer.Option("tcp", "--robot-site", help="teacher: --robot's end-effector site, the gripper frame at the grasp centre."),
    starts: str = typer.Option("non-graspable", "--starts",
                               help="teacher: non-graspable (the task), perturbed (references pushed aside: a check that it learns) or mixed (either, even odds)."),
    perturbation: float = typer.Option(1.0, "--perturbation", min=0.0, max=1.0,
                                       help="teacher: how far perturbed starts go, a share of 8 cm and 90° (above 1/6)."),
    episode_steps: int = typer.Option(300, "--episode-steps", min=1,
                                      help="teacher: control steps an episode (the paper's 300, 30 s); evaluation keeps 300."),
    approach: str = typer.Option("any", "--approach",
                                 help="teacher: which top-down grasp a non-graspable start defeats: any (a gripper free "
                                      "to move: every start on a face no grasp works from) or fixed (the gripper at its "
                                      "fixed approach pose, the paper's: pushes and turns on a graspable face count too)."),
    max_rise: float = typer.Option(None, "--max-rise", min=0.0,
                                   help="teacher: keep only starts with a reference whose centre of mass is at most this "
                                        "much higher (m): reachable by pushing and toppling; default every start."),
    drop_region: float = typer.Option(None, "--drop-region", min=0.01,
                                      help="teacher: drop the non-graspable starts within this half-width (m) of the point "
                                           "under the gripper home; default the whole workspace (0.15)."),
    symmetric: bool = typer.Option(False, "--symmetric",
                                   help="teacher: references closed under each object's rotational symmetries (a cup "
                                        "turned about its axis is the same state); default the references as built."),
    objective: str = typer.Option("graspability", "--objective",
                                  help="teacher: graspability (GOMP: any reference), goal (the goal-conditioned baseline: one "
                                       "reference drawn at each reset, the actor told it) or nearest (the nearest-reference oracle)."),
    references: int = typer.Option(None, "--references", min=1,
                                   help="teacher: only each object's first G references (the reference-count ablation)."),
    tau: float = typer.Option(None, "--tau", min=0.0,
                              help="teacher: the soft minimum's temperature (m); 0: the hard minimum; default gomp.field's 0.01."),
    lam: float = typer.Option(None, "--lam", min=0.0, help="teacher: the anchor term's weight; 0: no anchor; default gomp.field's 0.5."),
    timestep: float = typer.Option(None, "--timestep", min=1e-4, max=0.05,
                                   help="teacher: the physics step (s); default the environment's 1/160, half the paper's "
                                        "1/80, at which the shoulder's servos chatter (BENCHMARKS.md issue 18, check Z3); "
                                        "0.0125 reproduces the runs before it."),
    teacher: Path = typer.Option(None, "--teacher", exists=True, dir_okay=False,
                                 help="student: the teacher to distil (DIR/teacher.pt of gomp train --task teacher)."),
    arm_occlusion: bool = typer.Option(None, "--arm-occlusion/--no-arm-occlusion",
                                       help="student: the arm hides what is behind it from the cameras (the default, as a "
                                            "real camera sees it), or not; a resumed run keeps its own."),
    seed: int = typer.Option(0, "--seed"),
) -> None:
    """Train on a build's graspable sets (its training split; the field is selected on its validation split)."""
    _check_task(task)
    sets = open_sets(graspsets)
    if task == "teacher":
        _train_teacher(sets, out, {"envs": envs, "iterations": iterations, "learning_epochs": ppo_epochs, "seed": seed,
                                   "velocity_start": velocity_start, "action_start": action_start, "ramp": ramp,
                                   "critic_warmup": critic_warmup, "entropy_coef": entropy_coef},
                       objects.split(",") if objects else None, resume, init,
                       _robot(robot, robot_site) | {"starts": starts, "perturbation": perturbation, "max_rise": max_rise,
                                                     "drop_region": drop_region, "episode_steps": episode_steps, "symmetric": symmetric,
                                                     "approach": approach, "objective": objective, "references": references}
                       | {k: v for k, v in (("tau", tau), ("lam", lam), ("timestep", timestep)) if v is not None})
    elif task == "student":
        _train_student(sets, out, teacher, envs, iterations, resume, seed,
                       {} if arm_occlusion is None else {"arm_occlusion": arm_occlusion})
    else:
        _train_field(sets, out, epochs, states, seed)


def _train_field(sets, out: Path, epochs: int, states: int, seed: int) -> None:
    from gomp.runners.field import TrainConfig, train as train_field
    from gomp_data.errors import GompDataError

    out.parent.mkdir(parents=True, exist_ok=True)
    with progress() as bar:
        task_id = bar.add_task("epochs (building samples first)", total=epochs)

        def report(epoch: int, train_loss: float, validation_loss: float) -> None:
            bar.update(task_id, completed=epoch + 1, description=f"train {train_loss:.3f}  validation {validation_loss:.3f}")

        try:
            history = train_field(sets, out, TrainConfig(states=states, epochs=epochs, seed=seed), progress=report)
        except GompDataError as e:
            raise usage_error(str(e))
    console.print(f"best validation loss {min(history['validation']):.4f}: {out} (losses: {out.with_suffix('.png')})")


def _check_run_folder(out: Path, resume: bool, task: str) -> None:
    """A policy run writes a folder; `--resume` needs a checkpoint in it."""
    from gomp.runners.teacher import latest_checkpoint

    if out.suffix == ".pt":
        raise usage_error(f"--out {out}: the {task} writes a folder (checkpoints, curve, TensorBoard logs), not a .pt file")
    if resume and (not out.is_dir() or latest_checkpoint(out) is None):
        raise usage_error(f"--resume: no checkpoint (model_<iteration>.pt) in {out}")


def _train_student(sets, out: Path, teacher: Path | None, envs: int, iterations: int, resume: bool, seed: int,
                   env_config: dict) -> None:
    from gomp.runners.student import StudentConfig, train as train_student
    from gomp_data.errors import GompDataError

    if teacher is None:
        raise usage_error("--task student needs --teacher CKPT (DIR/teacher.pt of gomp train --task teacher)")
    _check_run_folder(out, resume, "student")
    with progress() as bar:
        task_id = bar.add_task("distillation iterations (drawing initial states first)", total=iterations)

        def report(it: int, point: dict) -> None:
            bar.update(task_id, completed=it + 1, description=f"iteration {it}  action {point['action']:.4f}  "
                                                               f"d̄ {point['distance']:.4f}")

        try:
            curve = train_student(sets, out, teacher, StudentConfig(envs=envs, iterations=iterations, seed=seed),
                                  resume=resume, progress=report, **env_config)
        except (GompDataError, ValueError) as e:
            raise usage_error(str(e))
    last = curve[-1]
    console.print(f"iteration {last['iteration']}: MSE(action) {last['action']:.4f}, Huber(d̄) {last['distance']:.4f}, "
                  f"MSE(position) {last['position']:.5f}, MSE(6D) {last['rotation']:.4f}; checkpoints, curve.png and "
                  f"TensorBoard logs in {out}")


def _robot(robot: Path | None, site: str) -> dict:
    """The environment's robot options: a file (absolute, as the checkpoint records it) and its site."""
    return {"robot": str(robot.resolve()), "robot_site": site} if robot else {}


def _train_teacher(sets, out: Path, config: dict, objects: list[str] | None, resume: bool, init: Path | None,
                   env_config: dict) -> None:
    from gomp.runners.teacher import TeacherConfig, train as train_teacher
    from gomp_data.errors import GompDataError

    _check_run_folder(out, resume, "teacher")
    if init and resume:
        raise usage_error("--init starts a fresh run; --resume continues one from its own checkpoint (and its own start)")
    unknown = sorted(set(objects or []) - set(sets.object_ids))
    if unknown:
        raise usage_error(f"--objects: {', '.join(unknown)} not in {sets.url} (objects with references only)")
    with progress() as bar:
        task_id = bar.add_task("PPO iterations (drawing initial states first)", total=config["iterations"])

        def report(it: int, point: dict) -> None:
            rate = "" if point["success_rate"] is None else f"  success {point['success_rate']:.0%}"
            bar.update(task_id, completed=it + 1, description=f"iteration {it}{rate}")

        try:
            curve = train_teacher(sets, out, TeacherConfig(**config), resume=resume, objects=objects, progress=report,
                                  init=init, **env_config)
        except (GompDataError, ValueError) as e:
            raise usage_error(str(e))
    rates = [c["success_rate"] for c in curve[-20:] if c["success_rate"] is not None]
    last = f"success {sum(rates) / len(rates):.1%} over the last {len(rates)} iterations with episodes" if rates else "no episode ended yet"
    console.print(f"{last}; checkpoints, curve.png and TensorBoard logs in {out}")


@app.command("eval")
def eval_(
    checkpoint: Path = typer.Option(..., "--checkpoint", exists=True, dir_okay=False, help="A checkpoint from gomp train."),
    graspsets: str = typer.Option(None, "--graspsets", help="The build to evaluate on; default: the one the checkpoint was trained on."),
    split: str = typer.Option(None, "--split", help="field: test (default), validation, training or all; "
                                                  "teacher: seen, unseen or all (default)."),
    task: str = typer.Option("field", "--task", help="field: the transition-signal validation; teacher: the paper's Table 1; "
                                                     "student: the closed loop, the paper's Table 2."),
    out: Path = typer.Option(None, "--out", help="Report path stem (.json, .png, .npz); default: beside the checkpoint."),
    poses: int = typer.Option(100, "--poses", min=0, help="field: random orientations dropped per object."),
    perturbed: int = typer.Option(50, "--perturbed", min=0, help="field: perturbed references per object."),
    episodes: int = typer.Option(20, "--episodes", min=1, help="teacher: episodes per object."),
    json_path: Path = typer.Option(None, "--json", help="teacher: the report's path (default OUT.json)."),
    robot: Path = typer.Option(None, "--robot", exists=True, dir_okay=False,
                               help="teacher: a Panda MJCF in place of the one the policy trained with."),
    robot_site: str = typer.Option("tcp", "--robot-site", help="teacher: --robot's end-effector site."),
    max_rise: float = typer.Option(None, "--max-rise", min=0.0,
                                   help="teacher, student: only starts with a reference at most this much higher (m); "
                                        "default every non-graspable start, whatever the training kept."),
    starts: str = typer.Option("non-graspable", "--starts",
                               help="teacher, student: non-graspable (the paper's test, whatever the training started "
                                    "from), perturbed (references pushed aside) or mixed."),
    perturbation: float = typer.Option(1.0, "--perturbation", min=0.0, max=1.0,
                                       help="teacher, student: how far perturbed starts go, a share of 8 cm and 90°."),
    drop_region: float = typer.Option(None, "--drop-region", min=0.01,
                                      help="teacher, student: non-graspable starts dropped within this half-width (m) of the "
                                           "point under the gripper home; default the whole workspace (0.15)."),
    approach: str = typer.Option(None, "--approach",
                                 help="teacher, student: which top-down grasp a non-graspable start defeats: any or "
                                      "fixed (see gomp train --help); default as the policy trained."),
    symmetric: bool = typer.Option(None, "--symmetric/--strict",
                                   help="teacher, student: success up to each object's rotational symmetries, or against "
                                        "the references as built; default as the policy trained."),
    epsilon: float = typer.Option(None, "--epsilon", min=0.0,
                                  help="student: the stopping rule's ε; default the student's own (chosen at the end of "
                                       "its training, in its checkpoint)."),
    window: int = typer.Option(None, "--window", min=1, help="student: the stopping rule's K; default the student's own."),
    no_stop: bool = typer.Option(False, "--no-stop",
                                 help="student: evaluate it as the teacher is (the paper's Table 1 student row): episodes "
                                      "end at a success, no stopping rule, no grasp."),
    refine: str = typer.Option(None, "--refine", help="student: refine the grasp at a stop with this SE(3)-diffusion "
                                                      "sampler on the partial cloud (se3dif-compact, the shipped one, or "
                                                      "a checkpoint file); default: execute the prediction."),
    seed: int = typer.Option(0, "--seed"),
) -> None:
    """Evaluate a trained network on a build's objects: the field's transition signal at rest
    (MuJoCo grasp trials), the teacher's episodes from non-graspable poses, or the student's
    closed loop (manipulate, stop, grasp)."""
    _check_task(task)
    out = out or checkpoint.with_name(checkpoint.stem + "-eval")
    env_config = ({"max_rise": max_rise, "drop_region": drop_region, "starts": starts, "perturbation": perturbation}
                  | {k: v for k, v in (("symmetric", symmetric), ("approach", approach)) if v is not None})
    if task == "student" and no_stop:
        from gomp.runners.student_eval import evaluate_manipulation, read_student

        _eval_teacher(checkpoint, graspsets, split or "all", episodes, json_path or out.with_suffix(".json"), out, seed,
                      env_config, read_student, evaluate_manipulation, "student")
    elif task == "student":
        _eval_student(checkpoint, graspsets, split or "all", episodes, json_path or out.with_suffix(".json"), seed, refine,
                      (epsilon, window), env_config)
    elif task == "teacher":
        _eval_teacher(checkpoint, graspsets, split or "all", episodes, json_path or out.with_suffix(".json"), out, seed,
                      _robot(robot, robot_site) | env_config)
    else:
        _eval_field(checkpoint, graspsets, split or "test", out, poses, perturbed, seed)


def _policy_and_objects(read, checkpoint: Path, graspsets: str | None, split: str, task: str):
    """A policy file (`read`), the build to run it on (its own by default) and the objects of
    `split` there: seen (those it trained on), unseen, or all; a usage error for each misfit."""
    from gomp_data.errors import GompDataError

    if split not in ("seen", "unseen", "all"):
        raise usage_error(f"--split {split!r}: for the {task}, choose seen, unseen or all")
    try:
        policy = read(checkpoint)
    except GompDataError as e:
        raise usage_error(str(e))
    sets = open_sets(graspsets or policy["graspsets"])
    seen = set(policy["training_objects"])
    objects = [i for i in sets.object_ids if split == "all" or (i in seen) == (split == "seen")]
    if not objects:
        raise usage_error(f"{sets.url}: no {split} object with references")
    return policy, sets, objects


def _eval_student(checkpoint: Path, graspsets: str | None, split: str, episodes: int, json_path: Path, seed: int,
                  refine: str | None, stopping: tuple[float | None, int | None], env_config: dict) -> None:
    import json

    from gomp.modules.grasp_refinement import RefineConfig
    from gomp.runners.student_eval import LoopConfig, evaluate, read_student
    from gomp_data.errors import GompDataError

    student, sets, objects = _policy_and_objects(read_student, checkpoint, graspsets, split, "student")
    with progress() as bar:
        task_id = bar.add_task("closed-loop episodes (drawing initial states first)", total=len(objects) * episodes)
        try:
            config = LoopConfig(episodes=episodes, epsilon=stopping[0], window=stopping[1],
                                refine=None if refine is None else RefineConfig(refine), seed=seed)
            report = evaluate(student, sets, objects, config,
                              progress=lambda done, total: bar.update(task_id, completed=done, total=total), **env_config)
        except (GompDataError, ValueError) as e:
            raise usage_error(str(e))
    json_path.parent.mkdir(parents=True, exist_ok=True)
    json_path.write_text(json.dumps(report, indent=1) + "\n")
    for object_id, reason in report["left_out"].items():
        warn(f"{object_id} left out: {reason}")
    table = figures_table(f"student at iteration {report['checkpoint_iteration']}: stop when d̄ < {report['epsilon']} "
                          f"for {report['window']} steps",
                          ("objects", "episodes", "manipulation", "grasp after stop", "total",
                           "direct grasp (refined)" if report["refine"] else "direct grasp", "time to a grasp"))

    def rate(value) -> str:
        return "—" if value is None else f"{value:.1%}"

    def direct_rates(s: dict) -> str:
        """The direct grasp's rate, and with --refine the refined one beside it (one column, so
        that the table keeps to 80 characters)."""
        plain = rate(s["direct_grasp_success_rate"])
        return f"{plain} ({rate(s['direct_grasp_refined_success_rate'])})" if report["refine"] else plain

    for name, s in [(n, report[n]) for n in ("seen", "unseen", "overall")] + [
            (f"  {o} ({'seen' if s['seen'] else 'unseen'})", s) for o, s in report["objects"].items()]:
        if s["episodes"]:
            time = "—" if s["average_time_s"] is None else f"{s['average_time_s']:.1f} s"
            table.add_row(name, str(s["episodes"]), rate(s["success_rate"]), rate(s["grasp_success_after_stop"]),
                          rate(s["total_success_rate"]), direct_rates(s), time)
    console.print(table)
    console.print(f"report {json_path}")


def _eval_teacher(checkpoint: Path, graspsets: str | None, split: str, episodes: int, json_path: Path, out: Path,
                  seed: int, env_config: dict, read=None, evaluate=None, role: str = "teacher") -> None:
    """The paper's Table 1 for a teacher, or with `read` and `evaluate` for a student run the same way."""
    import json

    from gomp.runners import teacher_eval
    from gomp.runners.teacher import read_policy
    from gomp_data.errors import GompDataError
    from gomp_data.render import render_episodes

    evaluate = evaluate or teacher_eval.evaluate
    policy, sets, objects = _policy_and_objects(read or read_policy, checkpoint, graspsets, split, role)
    config = teacher_eval.EvalConfig(episodes=episodes, seed=seed)
    with progress() as bar:
        task_id = bar.add_task("episodes (drawing initial states first)", total=len(objects) * episodes)
        try:
            report, rows = evaluate(policy, sets, objects, config, progress=lambda done, total: bar.update(task_id, completed=done, total=total), **env_config)
        except (GompDataError, ValueError) as e:
            raise usage_error(str(e))
    json_path.parent.mkdir(parents=True, exist_ok=True)
    json_path.write_text(json.dumps(report, indent=1) + "\n")
    render_episodes(rows, out.with_suffix(".png"))
    for object_id, reason in report["left_out"].items():
        warn(f"{object_id} left out: {reason}")
    table = figures_table(f"{role} at iteration {report['checkpoint_iteration']}, {report['episodes_per_object']} episodes an object",
                          ("objects", "episodes", "success rate", "average time to success", "final d̄"))

    def row(name: str, s: dict) -> None:
        if s["episodes"]:
            time = "—" if s["average_time_s"] is None else f"{s['average_time_s']:.1f} s"
            table.add_row(name, str(s["episodes"]), f"{s['success_rate']:.1%}", time, f"{s['final_dbar']:.3f}")

    for name in ("seen", "unseen", "overall"):
        row(name, report[name])
    for object_id, s in report["objects"].items():
        row(f"  {object_id} ({'seen' if s['seen'] else 'unseen'})", s)
    console.print(table)
    if report["unstable_episodes"]:
        warn(f"{len(report['unstable_episodes'])} episodes ended in an unstable simulation and are not counted")
    console.print(f"report {json_path}, one episode an object {out.with_suffix('.png')}")


def _eval_field(checkpoint: Path, graspsets: str | None, split: str, out: Path, poses: int, perturbed: int, seed: int) -> None:
    from gomp.runners.field_eval import EvalConfig, evaluate_field, write_report
    from gomp.runners.field import load
    from gomp_data.errors import GompDataError
    from gomp_data.splits import Split

    if poses + perturbed == 0:
        raise usage_error("--poses and --perturbed are both 0: nothing to evaluate")
    try:
        net, meta = load(checkpoint)
    except GompDataError as e:
        raise usage_error(str(e))
    graspsets = graspsets or meta.get("graspsets")
    if not graspsets:
        raise usage_error(f"{checkpoint} does not name the build it was trained on: pass --graspsets")
    sets = open_sets(graspsets)
    own = sets.url == meta.get("graspsets")
    try:  # the checkpoint's own build: the split it recorded; another build: that build's
        recorded = Split.from_dict(meta["split"]) if own else sets.split()
        objects = [i for i in recorded.side(split) if i in sets.object_ids]
    except GompDataError as e:
        raise usage_error(str(e))
    if not objects:
        raise usage_error(f"{graspsets}: no object with references in its {split} split; choose another --split")
    seen = sorted(set(objects) & set(meta["training_objects"]))
    if seen:
        warn(f"{len(seen)} of the {len(objects)} objects were trained on: {', '.join(seen)}")
    if own and meta["shards"] != {s["path"]: s["sha256"] for s in sets.shards}:
        warn("these shards differ from those the checkpoint was trained on")
    try:
        with progress() as bar:
            task_id = bar.add_task(f"{split} objects", total=len(objects))
            report, results = evaluate_field(net, sets, objects, EvalConfig(poses=poses, perturbed=perturbed, seed=seed),
                                             progress=lambda object_id: bar.update(task_id, advance=1, description=object_id))
    except GompDataError as e:  # an object's assets that cannot be fetched, say
        raise usage_error(str(e))
    if not len(results.graspable):
        raise usage_error(f"no pose to evaluate: none of the {poses} drops per object came to rest, and --perturbed is 0")
    report["split"] = split
    write_report(report, results, out)
    o = report["overall"]
    files = f"{out.with_suffix('.json')}, {out.with_suffix('.png')}"
    if o["graspable"] in (0, o["poses"]):
        which = "none" if o["graspable"] == 0 else "every one"
        console.print(f"{o['poses']} poses of {len(objects)} {split} objects, {which} graspable (by the trial of its predicted "
                      f"grasp): with one class there is no AUROC or ε to report; {files}")
        return
    below = (f"success below ε {o['success_rate_below_epsilon']:.1%} ({o['below_epsilon']} poses)" if o["below_epsilon"]
             else "no pose below ε")
    console.print(f"{o['poses']} poses of {len(objects)} {split} objects, {o['graspable']} graspable: "
                  f"AUROC {o['auroc_predicted']:.3f} (true d̄ {o['auroc_true']:.3f}); ε = {report['epsilon']:.3f}, {below}; {files}")
