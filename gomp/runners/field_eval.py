"""`gomp eval --task field`: the paper's validation of the transition signal, in simulation.

Objects (by default the test split of the build, which the network never trained or was
selected on; any side of any build's split, `--split all` for every object) are dropped in random orientations and come
to rest, and are placed at perturbed references (shifted and turned on the table, so also at
rest): random drops alone are seldom near a reference, which leaves too few graspable poses to
measure a separation on. The network reads each pose's partial cloud and predicts d̄ and a
grasp; the pose is graspable when that grasp, executed top-down, passes the tests of a
reference's re-grasp (`gomp_data.sim.TopDownRegrasp`: the open gripper clear of the object, the annotator's
MuJoCo trial, the fingertips above the table). The report: the AUROC of −d̄ for that label, ε
(the threshold of the best F_0.5 score, precision counted twice), the trial's success rate
below ε, and the histogram of d̄ for the two classes (the paper's figure 6). The true d̄ of each
pose, from its references, is reported beside the prediction, to tell the field from the network.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from scipy.stats import rankdata

from gomp.field import EPSILON
from gomp.field.network import FieldNet
from gomp.modules.graspability import grasp_poses
from gomp.envs.observations import partial_cloud
from gomp.field.states import object_states
from gomp_data.seeds import derive_seed
from gomp_data.shards import GraspSets
from gomp_data.sim import RegraspParams, SimObject, TopDownRegrasp


KINDS = ("random resting poses", "perturbed references")
BETA = 0.5
"""ε maximises F_β of the trigger: 0.5 counts precision twice as much as recall."""
EPSILON_SWEEP = (0.05, 0.1, 0.15, 0.2, 0.3, 0.5)
"""Thresholds the report also gives the success rate below, for a user who wants a precision."""


@dataclass(frozen=True)
class EvalConfig:
    poses: int = 100
    """Random orientations dropped per object (those that do not come to rest are dropped)."""
    perturbed: int = 50
    """Perturbed references per object."""
    seed: int = 0


@dataclass
class PoseResults:
    object_id: np.ndarray
    kind: np.ndarray
    """(N,) 0 random resting pose, 1 perturbed reference."""
    predicted: np.ndarray
    """(N,) the network's d̄."""
    true: np.ndarray
    """(N,) d̄ from the object's references."""
    graspable: np.ndarray
    """(N,) the predicted grasp passed the top-down re-grasp (clear of the object, held, above the table)."""


def auroc(scores: np.ndarray, positive: np.ndarray) -> float:
    """P(score of a random positive > score of a random negative), ties counted half
    (the Mann–Whitney U statistic over the product of the class sizes). NaN with one class."""
    positive = np.asarray(positive, dtype=bool)
    n_pos, n_neg = int(positive.sum()), int((~positive).sum())
    if n_pos == 0 or n_neg == 0:
        return float("nan")
    ranks = rankdata(scores)
    return float((ranks[positive].sum() - n_pos * (n_pos + 1) / 2) / (n_pos * n_neg))


def choose_epsilon(dbar: np.ndarray, graspable: np.ndarray, beta: float = BETA) -> float:
    """The threshold ε that maximises the F-score (F_β) of "d̄ < ε" as a predictor of a graspable
    pose, taken midway between consecutive distinct values so that no pose sits on it; NaN when
    no pose is graspable. β < 1 weighs precision above recall: a transition that fires at a pose
    the grasp then fails costs the episode, one that waits costs a few more steps."""
    order = np.argsort(dbar, kind="stable")
    d, g = np.asarray(dbar)[order], np.asarray(graspable)[order]
    if not g.any():
        return float("nan")
    hits = np.cumsum(g)
    precision, recall = hits / np.arange(1, len(g) + 1), hits / hits[-1]
    f = (1 + beta**2) * precision * recall / np.maximum(beta**2 * precision + recall, 1e-12)
    f[np.append(d[1:] == d[:-1], False)] = -1.0  # no threshold fits between equal values
    i = int(np.argmax(f))
    return float((d[i] + d[i + 1]) / 2 if i + 1 < len(d) else d[i] + 1e-6)


def predict(net: FieldNet, clouds: np.ndarray, batch_size: int = 256) -> tuple[np.ndarray, np.ndarray]:
    """The network's d̄ (N,) and world grasp (N, 4, 4) for clouds (N, 512, 3)."""
    dbar, grasps = [], []
    with torch.no_grad():
        for i in range(0, len(clouds), batch_size):
            out = net(torch.from_numpy(clouds[i:i + batch_size]))
            dbar.append(out["dbar"].double().numpy())
            grasps.append(grasp_poses(out))
    return np.concatenate(dbar), np.concatenate(grasps)


def object_poses(net: FieldNet, sets: GraspSets, object_id: str, params: RegraspParams, config: EvalConfig) -> PoseResults:
    """One object's resting poses (random drops and perturbed references), predicted and labelled."""
    record = sets.record(object_id)
    rng = np.random.default_rng(derive_seed(config.seed, object_id, "field-eval"))
    obj = SimObject(sets.local_assets(object_id))
    states = object_states(record, obj, config.poses, config.perturbed, rng)
    predicted, T_world_grasp = predict(net, np.stack([partial_cloud(obj.mesh, T, rng) for T in states.T_world_obj]))
    _, ok = TopDownRegrasp(obj, params).run(states.T_world_obj, T_world_grasp)
    return PoseResults(np.full(len(ok), object_id), states.kind, predicted, states.dbar, ok)


def subset(results: PoseResults, mask: np.ndarray) -> PoseResults:
    return PoseResults(*(v[mask] for v in vars(results).values()))


def summary(results: PoseResults, epsilon: float) -> dict:
    """Counts, AUROC of predicted and true d̄, and the trial's success rate below ε."""
    g, below = results.graspable, results.predicted < epsilon
    return {"poses": int(len(g)), "graspable": int(g.sum()),
            "auroc_predicted": auroc(-results.predicted, g), "auroc_true": auroc(-results.true, g),
            "below_epsilon": int(below.sum()),
            "success_rate_below_epsilon": float(g[below].mean()) if below.any() else float("nan"),
            "success_rate_above_epsilon": float(g[~below].mean()) if (~below).any() else float("nan")}


def evaluate_field(net: FieldNet, sets: GraspSets, object_ids: list[str], config: EvalConfig = EvalConfig(),
                   progress=None) -> tuple[dict, PoseResults]:
    """The report over `object_ids`: overall with ε chosen on all poses, at the default ε, at a
    sweep of ε, per kind of pose and per object."""
    params = RegraspParams.from_build(sets.manifest["build"])
    parts = []
    for object_id in object_ids:
        parts.append(object_poses(net, sets, object_id, params, config))
        if progress:
            progress(object_id)
    results = PoseResults(*(np.concatenate(f) for f in zip(*(vars(p).values() for p in parts))))
    epsilon = choose_epsilon(results.predicted, results.graspable)
    per_object = {p.object_id[0]: summary(p, epsilon) for p in parts}
    per_kind = {name: summary(subset(results, results.kind == k), epsilon) for k, name in enumerate(KINDS)}
    sweep = {f"{e:g}": summary(results, e) for e in EPSILON_SWEEP}
    report = {"task": "field", "config": asdict(config), "objects": object_ids, "epsilon": epsilon, "epsilon_f_beta": BETA,
              "overall": summary(results, epsilon), "at_default_epsilon": {"epsilon": EPSILON, **summary(results, EPSILON)},
              "by_epsilon": sweep, "per_kind": per_kind, "per_object": per_object}
    return report, results


def plot_histogram(results: PoseResults, epsilon: float, path: Path) -> None:
    """Predicted d̄ of graspable and non-graspable poses, each class normalised, with ε (the paper's figure 6a)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4), dpi=90)
    d = results.predicted
    bins = np.linspace(min(d.min(), 0.0), d.max(), 40) if len(d) else np.linspace(0.0, 1.0, 40)
    for mask, name, colour in ((results.graspable, "graspable", "tab:green"), (~results.graspable, "not graspable", "tab:red")):
        if mask.any():  # an empty class has no density
            ax.hist(results.predicted[mask], bins=bins, density=True, alpha=0.6, color=colour, label=f"{name} ({int(mask.sum())} poses)")
    if np.isfinite(epsilon):
        ax.axvline(epsilon, color="k", linestyle="--", label=f"ε = {epsilon:.3f}")
    ax.set_xlabel("predicted d̄")
    ax.set_ylabel("density (each class)")
    separation = auroc(-results.predicted, results.graspable)
    ax.set_title(f"objects at rest: AUROC {separation:.3f}" if np.isfinite(separation) else
                 "objects at rest: one class only, no AUROC", fontsize=9)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def _defined(value):
    """The report with undefined figures (NaN: an AUROC with one class, a rate over no poses) as
    JSON null, which every JSON reader accepts."""
    if isinstance(value, dict):
        return {k: _defined(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_defined(v) for v in value]
    return None if isinstance(value, float) and not np.isfinite(value) else value


def write_report(report: dict, results: PoseResults, out: Path) -> None:
    """`out`.json (the report), `out`.png (the histogram), `out`.npz (every pose)."""
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps(_defined(report), indent=2))
    plot_histogram(results, report["epsilon"], out.with_suffix(".png"))
    np.savez(out.with_suffix(".npz"), **vars(results))
