"""DTWIL surrogate-demonstration generation (paper Algorithm 1), resumable.

Each iteration picks the next expert trajectory (round robin), retrains the dynamics ensemble on
the expert transitions plus every rollout so far, aligns one episode in the real constrained
env with :class:`~surrogate.planning.alignment.AlignmentController`, adds the rollout to the
model data, and keeps per expert trajectory the surrogate with the lowest DTW to it. The run
stops when the environment-step budget is spent.

A checkpoint is written after every alignment episode (``state.json``, ``model.npz``,
``rollouts.npz``, ``surrogates.npz``; plain arrays and JSON, no pickle, each written atomically),
and :func:`generate_surrogates` with ``resume=True`` continues from it. Every random choice is
seeded from ``(seed, iteration)``, so an interrupted and resumed run equals an uninterrupted one.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

from acgym.datasets import Trajectory
from acgym.dtw import dtw, metric_normalizer
from acgym.errors import ACILError
from acgym.io_utils import atomic_path
from acgym.tasks import get_task
from surrogate.models import FallRiskModel, ProbabilisticEnsemble
from surrogate.planning.alignment import AlignmentController, PlannerConfig
from surrogate.planning.termination import termination_fn


@dataclass
class ModelConfig:
    """Dynamics ensemble and its training (PETS/mbrl-lib defaults)."""

    ensemble_size: int = 5
    hidden: int = 200
    n_layers: int = 4
    epochs: int = 50
    """Maximum epochs per retraining (early stopping on held-out data ends most sooner)."""
    patience: int = 5
    batch_size: int = 256
    lr: float = 1e-3


@dataclass
class DTWILConfig:
    """One DTWIL run."""

    task: str
    """Task id or label, e.g. ``"ACIL/Maze2d-MB-v0"`` or ``"M+B"``."""
    budget: int = 50_000
    """Total real environment steps over all alignment episodes (paper: 50K)."""
    seed: int = 0
    episode_cap: float = 5.0
    """An alignment episode stops after ``ceil(episode_cap * T_expert)`` steps at the latest
    (it also stops when the expert trajectory is consumed or the env ends)."""
    bound: float | tuple | None = None
    """Constraint bound (default: the paper's)."""
    device: str = "auto"
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    model: ModelConfig = field(default_factory=ModelConfig)

    @classmethod
    def from_dict(cls, data: dict) -> DTWILConfig:
        data = dict(data)
        sections = {}
        for name, section in (("planner", PlannerConfig), ("model", ModelConfig)):
            values = dict(data.pop(name, {}))
            known = {f.name for f in fields(section)}
            unknown = sorted(set(values) - known)
            if unknown:
                raise ACILError(f"unknown {name} setting(s) {unknown}; choose from "
                                f"{sorted(known)}")
            if isinstance(values.get("state_indices"), list):
                values["state_indices"] = tuple(values["state_indices"])
            sections[name] = section(**values)
        planner, model = sections["planner"], sections["model"]
        if isinstance(data.get("bound"), list):
            data["bound"] = tuple(data["bound"])
        return cls(**data, planner=planner, model=model)


#: Named settings. ``quick``: a few minutes on a laptop CPU (tests, ``acil demo``);
#: ``medium``: about a tenth of the paper planner's cost per step, half its budget, for the
#: MuJoCo tasks on a 2-core CPU (``docs/results/dtwil.md``); ``paper``: PETS-like planner at the
#: paper's 50K budget.
PROFILES: dict[str, dict] = {
    "quick": {
        "budget": 3000,
        "planner": {"horizon": 10, "population": 100, "elites": 10, "cem_iterations": 3},
        "model": {"ensemble_size": 5, "hidden": 64, "n_layers": 2, "epochs": 30},
    },
    "medium": {
        "budget": 25_000,
        "planner": {"horizon": 15, "population": 200, "elites": 20, "cem_iterations": 3},
        "model": {"ensemble_size": 5, "hidden": 200, "n_layers": 3, "epochs": 30},
    },
    "paper": {"budget": 50_000},
}


#: Planner settings one base env needs whatever the profile (applied before the caller's
#: overrides). Maze2d: control at 100 Hz and, under M+B, a tenth of the expert's acceleration, so
#: a 10-step (0.1 s) lookahead barely tells candidates apart. With the simulator as the model a
#: horizon of 10 fails demo 0 and 30 reaches its goal; demo 1 takes 553 steps at horizon 30 and
#: 477 at 50. With the learned ensemble (quick profile, 50K steps, seed 0) the surrogates reach
#: the goal in 26 % / 63 % / 83 % of the demos at horizons 10 / 30 / 50
#: (``docs/results/dtwil_history.md``). Since the fifteenth session also smooth (beta 2) CEM
#: samples, as Hopper: PETS' white noise averages out over a 50-step plan, so the surrogates
#: drove softly (a fifth of their steps at the box) and timed out on long demos; with beta 2
#: two thirds of their steps are at the box, they reach the goal more often and BC on them is
#: ahead of projected BC on M+B (``docs/results/dtwil.md``, "Fifteenth session").
#: Hopper: the setting of the best H+B and H+M runs (fifth and sixth sessions): 30 steps ahead,
#: a termination penalty of 10 for plans predicted to fall, smooth (beta 2) CEM samples, and the
#: DTW counting torso height and angle three times and each joint angle twice (the hopper falls
#: when its pose drifts; velocities alone do not show that in time).
#: Since the ninth session also the learned fall risk (weight 10, 60 steps ahead,
#: ``surrogate.models.fall_risk``): with it the alignment episodes keep the hopper up for the
#: whole 1000 steps and the surrogates return about twice as much on H+B and H+M.
HOPPER_POSITION_WEIGHTED: tuple[int, ...] = (0, 0, 0, 1, 1, 1, 2, 2, 3, 3, 4, 4, 5, 6, 7, 8, 9, 10)
TASK_PLANNER_DEFAULTS: dict[str, dict] = {
    "ACIL/Maze2d-v0": {"horizon": 50, "noise_beta": 2.0},
    "ACIL/Hopper-v0": {
        "horizon": 30,
        "termination_penalty": 10.0,
        "noise_beta": 2.0,
        "state_indices": list(HOPPER_POSITION_WEIGHTED),
        "fall_risk_weight": 10.0,
        "fall_risk_within": 60,
    },
}


def make_config(task: str, profile: str = "paper", **overrides) -> DTWILConfig:
    """A :class:`DTWILConfig` from a profile, the task's :data:`TASK_PLANNER_DEFAULTS` and
    keyword overrides (nested dicts for ``planner`` and ``model``), later ones winning."""
    if profile not in PROFILES:
        raise ACILError(f"unknown profile {profile!r}; choose from {sorted(PROFILES)}")
    base = json.loads(json.dumps(PROFILES[profile]))
    base_id = get_task(task).base_id
    base.setdefault("planner", {}).update(TASK_PLANNER_DEFAULTS.get(base_id, {}))
    for key, value in overrides.items():
        if key in ("planner", "model"):
            base.setdefault(key, {}).update(value)
        elif value is not None:
            base[key] = value
    return DTWILConfig.from_dict({"task": task, **base})


def _config_differences(saved: dict, current: dict, prefix: str = "") -> list[str]:
    """``"key: checkpoint X, now Y"`` for every setting that differs (nested dicts flattened
    to ``planner.horizon`` and so on)."""
    out = []
    for key in sorted(set(saved) | set(current)):
        a, b = saved.get(key), current.get(key)
        if isinstance(a, dict) and isinstance(b, dict):
            out += _config_differences(a, b, f"{prefix}{key}.")
        elif a != b:
            out.append(f"{prefix}{key}: checkpoint {a!r}, now {b!r}")
    return out


@dataclass
class RunState:
    """What a checkpoint holds besides arrays."""

    iteration: int = 0
    env_steps: int = 0
    best_dtw: list = field(default_factory=list)
    """Per expert trajectory: DTW of its best surrogate so far (``inf`` = none yet)."""
    history: list = field(default_factory=list)
    """One record per alignment episode."""


# ---------------------------------------------------------------------- checkpoint i/o
def _save_npz(path: Path, arrays: dict) -> None:
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            np.savez(f, **arrays)


def _model_arrays(model: ProbabilisticEnsemble) -> dict:
    return {k: v.detach().cpu().numpy() for k, v in model.state_dict().items()}


def _load_model_arrays(model: ProbabilisticEnsemble, path: Path) -> None:
    with np.load(path) as data:
        model.load_state_dict({k: torch.as_tensor(data[k]) for k in data.files})


def _trajs_to_arrays(trajs: dict[int, Trajectory]) -> dict:
    out = {}
    for i, t in trajs.items():
        out[f"{i}/obs"], out[f"{i}/acts"] = t.obs, t.acts
        out[f"{i}/rews"] = t.rews if t.rews is not None else np.zeros(len(t.acts))
        out[f"{i}/terminal"] = np.array(t.terminal)
    return out


def _trajs_from_arrays(path: Path) -> dict[int, Trajectory]:
    out: dict[int, Trajectory] = {}
    with np.load(path) as data:
        ids = sorted({int(k.split("/")[0]) for k in data.files})
        for i in ids:
            out[i] = Trajectory(obs=data[f"{i}/obs"], acts=data[f"{i}/acts"],
                                rews=data[f"{i}/rews"], terminal=bool(data[f"{i}/terminal"]))
    return out


def load_rollouts(run_dir) -> list[Trajectory]:
    """Every alignment episode of a DTWIL checkpoint folder (``OUT`` or ``OUT/dtwil``), in
    the order they ran."""
    run = Path(run_dir)
    path = run / "rollouts.npz"
    if not path.exists():
        path = run / "dtwil" / "rollouts.npz"
    if not path.exists():
        raise ACILError(f"{run_dir} holds no DTWIL rollouts (no rollouts.npz in it or in its "
                        "dtwil/ folder)")
    return list(_trajs_from_arrays(path).values())


# ---------------------------------------------------------------------- the algorithm
@dataclass
class DTWILResult:
    surrogates: dict[int, Trajectory]
    """Best surrogate per expert trajectory index."""
    best_dtw: list[float]
    state: RunState
    config: DTWILConfig
    rollouts: list[Trajectory] = field(default_factory=list)
    """Every alignment episode, in the order they ran (``state.history[i]`` describes
    ``rollouts[i]``)."""


def load_result(run_dir) -> DTWILResult:
    """The :class:`DTWILResult` held by a DTWIL checkpoint folder (``OUT`` or ``OUT/dtwil``),
    as :func:`generate_surrogates` returned it, without running anything."""
    run = Path(run_dir)
    if not (run / "state.json").exists() and (run / "dtwil" / "state.json").exists():
        run = run / "dtwil"
    if not (run / "state.json").exists():
        raise ACILError(f"{run_dir} holds no DTWIL checkpoint (no state.json in it or in its "
                        "dtwil/ folder)")
    saved = json.loads((run / "state.json").read_text())
    state = RunState(**saved["run"])
    state.best_dtw = [math.inf if v is None else v for v in state.best_dtw]
    surrogates = (_trajs_from_arrays(run / "surrogates.npz")
                  if (run / "surrogates.npz").exists() else {})
    rollouts = load_rollouts(run) if (run / "rollouts.npz").exists() else []
    if len(rollouts) != len(state.history):
        raise ACILError(f"{run}: {len(state.history)} episodes in state.json but "
                        f"{len(rollouts)} rollouts in rollouts.npz; is the folder complete?")
    return DTWILResult(surrogates, list(state.best_dtw), state,
                       DTWILConfig.from_dict(saved["config"]), rollouts)


def reset_to_expert_start(env: gym.Env, expert: Trajectory, seed: int) -> np.ndarray:
    """Reset ``env`` to the expert's initial state: from its observation where the simulator
    allows (Maze2d, Hopper, HalfCheetah), else by the demonstration's reset seed (Wipe)."""
    try:
        obs, _ = env.reset(seed=seed, options={"initial_state": expert.obs[0]})
        return obs
    except ACILError:
        if expert.seed is None:
            raise
    obs, _ = env.reset(seed=expert.seed)
    if not np.allclose(obs, expert.obs[0], atol=1e-6):
        raise ACILError(f"reset(seed={expert.seed}) does not reproduce the expert's initial "
                        "observation; the demonstration and the environment do not match")
    return obs


def align_episode(env: gym.Env, controller: AlignmentController, expert: Trajectory,
                  max_steps: int, seed: int, progress=None) -> tuple[Trajectory, dict]:
    """Run one alignment episode from the expert's initial state; returns the surrogate and
    a summary (steps, return, final progression, why it ended)."""
    obs = reset_to_expert_start(env, expert, seed)
    observations, actions, rewards = [obs], [], []
    terminated = truncated = False
    reason = "cap"
    for _ in range(max_steps):
        action = controller.act(obs)
        obs, reward, terminated, truncated, info = env.step(action)
        observations.append(obs)
        actions.append(info["acgym"]["applied_action"])
        rewards.append(float(reward))
        if progress is not None:
            progress.update(1)
        if terminated or truncated:
            reason = "terminated" if terminated else "truncated"
            break
        if controller.done:
            reason = "expert consumed"
            break
    traj = Trajectory(obs=np.asarray(observations, dtype=np.float64),
                      acts=np.asarray(actions, dtype=np.float64),
                      rews=np.asarray(rewards, dtype=np.float64), terminal=bool(terminated))
    summary = {"steps": len(actions), "return": float(np.sum(rewards)), "t_pg": controller.t_pg,
               "expert_len": len(expert.acts), "end": reason}
    return traj, summary


def generate_surrogates(config: DTWILConfig, experts: list[Trajectory], out_dir,
                        resume: bool = False, progress: bool = True,
                        max_iterations: int | None = None, log=print,
                        tensorboard: bool = True) -> DTWILResult:
    """Run DTWIL's surrogate generation (Algorithm 1) and checkpoint into ``out_dir``.

    Args:
        config: the run's settings.
        experts: expert trajectories (unconstrained actions).
        out_dir: checkpoint folder; with ``resume=True`` an existing checkpoint is continued
            (its config must match, except that a larger budget extends the run; the last
            episode before the old budget may have been cut by it), without it an existing
            checkpoint is an error.
        max_iterations: stop after this many alignment episodes in this call (for tests and
            for splitting a run); the budget still bounds the total.
        tensorboard: also log each episode's DTW, return, length, progression and the
            model's held-out error to TensorBoard under ``out_dir/tb`` (``episodes.csv`` is
            always written).

    Returns:
        the best surrogate per expert trajectory and the run state.
    """
    spec = get_task(config.task)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    state_path = out / "state.json"
    if state_path.exists() and not resume:
        raise ACILError(f"{out} already holds a DTWIL checkpoint; pass resume=True (--resume) "
                        "to continue it or choose another folder")
    if not experts:
        raise ACILError("DTWIL needs at least one expert trajectory")
    torch.manual_seed(config.seed)
    model = ProbabilisticEnsemble(len(experts[0].obs[0]), len(experts[0].acts[0]),
                                  config.model.ensemble_size, config.model.hidden,
                                  config.model.n_layers, device=config.device, seed=config.seed)
    run = RunState(best_dtw=[math.inf] * len(experts))
    surrogates: dict[int, Trajectory] = {}
    rollouts: list[Trajectory] = []
    if state_path.exists():
        saved = json.loads(state_path.read_text())
        # fill settings added since the checkpoint was written with their defaults
        saved_config = json.loads(json.dumps(asdict(DTWILConfig.from_dict(saved["config"]))))
        current = json.loads(json.dumps(asdict(config)))
        # a larger budget extends the run; every other setting must match
        saved_budget = saved_config["budget"]
        saved_config["budget"] = current["budget"]
        if saved_config != current:
            diffs = _config_differences(saved_config, current)
            raise ACILError(f"the checkpoint in {out} was made with another config ("
                            + "; ".join(diffs) + "); resume with the same settings (e.g. "
                            "--planner KEY=VALUE) or use a new folder")
        loaded = load_result(out)
        run, surrogates, rollouts = loaded.state, loaded.surrogates, loaded.rollouts
        if config.budget < run.env_steps:
            raise ACILError(f"the checkpoint in {out} has already used {run.env_steps} env "
                            f"steps, more than --budget {config.budget}; resume with a budget "
                            f"of at least {run.env_steps} (it was {saved_budget})")
        if config.budget != saved_budget:
            log(f"budget changed from {saved_budget} to {config.budget} env steps")
        _load_model_arrays(model, out / "model.npz")
        log(f"resumed at iteration {run.iteration}, {run.env_steps} env steps")

    metric_norm = metric_normalizer([t.obs for t in experts])
    env = gym.make(spec.id, bound=config.bound) if config.bound is not None else gym.make(spec.id)
    constraint = env.get_wrapper_attr("constraint")
    terminal = termination_fn(spec.base_id)
    if config.planner.termination_penalty > 0 and terminal is None:
        log(f"note: {spec.base_id} never terminates; termination_penalty has no effect")
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=config.budget, initial=run.env_steps, desc=f"DTWIL {spec.label}",
                   unit="step")
    writer = None
    if tensorboard:
        from torch.utils.tensorboard import SummaryWriter

        writer = SummaryWriter(str(out / "tb"))
    done_here = 0
    while run.env_steps < config.budget and (max_iterations is None
                                             or done_here < max_iterations):
        it = run.iteration
        index = it % len(experts)
        expert = experts[index]
        t0 = time.time()
        data = experts + rollouts
        report = model.fit(np.concatenate([t.obs[:-1] for t in data]),
                           np.concatenate([t.acts for t in data]),
                           np.concatenate([t.obs[1:] for t in data]),
                           epochs=config.model.epochs, batch_size=config.model.batch_size,
                           lr=config.model.lr, patience=config.model.patience,
                           seed=config.seed * 1_000_003 + it)
        t_fit = time.time() - t0
        fall_risk = _fit_fall_risk(config, data, model.device, seed=config.seed * 1_000_003 + it)
        controller = AlignmentController(model, constraint, expert.obs, expert.acts,
                                         config.planner, seed=config.seed * 1_000_003 + it,
                                         termination_fn=terminal, fall_risk=fall_risk)
        cap = min(math.ceil(config.episode_cap * len(expert.acts)),
                  config.budget - run.env_steps)
        traj, summary = align_episode(env, controller, expert, cap,
                                      seed=config.seed * 1_000_003 + it, progress=bar)
        if not bool(constraint.is_feasible(traj.obs[:-1] if constraint.needs_obs else None,
                                           traj.acts, atol=1e-8).all()):
            raise ACILError("internal error: an executed surrogate action is infeasible")
        rollouts.append(traj)
        distance = dtw(metric_norm(traj.obs), metric_norm(expert.obs))
        improved = distance < run.best_dtw[index]
        if improved:
            run.best_dtw[index] = float(distance)
            surrogates[index] = traj
        run.env_steps += summary["steps"]
        run.iteration += 1
        done_here += 1
        run.history.append({"iteration": it, "expert": index, "dtw": float(distance),
                            "improved": bool(improved), "fit_epochs": report.epochs,
                            "model_val_mse": report.val_mse, "fit_seconds": t_fit,
                            "align_seconds": time.time() - t0 - t_fit, **summary})
        _checkpoint(out, config, run, model, rollouts, surrogates)
        if writer is not None:
            for key in ("dtw", "return", "steps", "t_pg", "model_val_mse"):
                writer.add_scalar(f"dtwil/{key}", run.history[-1][key], run.env_steps)
            writer.add_scalar("dtwil/best_dtw_mean", float(np.mean(
                [v for v in run.best_dtw if np.isfinite(v)])), run.env_steps)
            writer.flush()
        if bar is not None:
            bar.set_postfix(it=it, dtw=f"{distance:.2f}", ret=f"{summary['return']:.1f}")
    if bar is not None:
        bar.close()
    if writer is not None:
        writer.close()
    env.close()
    return DTWILResult(surrogates, list(run.best_dtw), run, config, rollouts)


def _fit_fall_risk(config: DTWILConfig, data: list[Trajectory], device, seed: int):
    """``FallRiskModel.probability`` fitted on the expert demos and every rollout so far, or
    None when the planner does not use it or no episode has terminated yet (nothing to learn
    a fall from). Refitted from scratch each iteration, so a resumed run is unchanged."""
    if config.planner.fall_risk_weight <= 0 or not any(t.terminal for t in data):
        return None
    risk = FallRiskModel(len(data[0].obs[0]), within=config.planner.fall_risk_within,
                         device=device, seed=seed)
    risk.fit(data, seed=seed)
    return risk.probability


def _checkpoint(out: Path, config, run: RunState, model, rollouts, surrogates) -> None:
    _save_npz(out / "model.npz", _model_arrays(model))
    _save_npz(out / "rollouts.npz", _trajs_to_arrays(dict(enumerate(rollouts))))
    _save_npz(out / "surrogates.npz", _trajs_to_arrays(surrogates))
    payload = {"config": asdict(config), "run": asdict(run)}
    payload["run"]["best_dtw"] = [None if math.isinf(v) else v for v in run.best_dtw]
    with atomic_path(out / "state.json") as tmp:
        Path(tmp).write_text(json.dumps(payload, indent=1))
    # a CSV of the episodes, for people who would rather look at a table
    lines = ["iteration,expert,steps,return,dtw,improved,t_pg,expert_len,end"]
    lines += [f"{h['iteration']},{h['expert']},{h['steps']},{h['return']:.4f},{h['dtw']:.4f},"
              f"{int(h['improved'])},{h['t_pg']},{h['expert_len']},{h['end']}"
              for h in run.history]
    with atomic_path(out / "episodes.csv") as tmp:
        Path(tmp).write_text("\n".join(lines) + "\n")
