"""DTWIL's settings: the dynamics model, the run, named profiles and per-env presets.

A :class:`DTWILConfig` is validated when it is built: every value of the run, the planner
(:class:`~surrogate.planning.alignment.PlannerConfig`) and the model (:class:`ModelConfig`) is
checked for type and range, and a bad one raises :class:`ConfigError` naming the field and
what it allows, before any work starts.

Settings come in two layers:

* a *profile* (:data:`PROFILES`: ``quick``, ``medium``, ``paper``) sets the compute: planner
  and model sizes and the default budget;
* an *env preset* (:data:`ENV_PRESETS`, keyed by the base env's id) adds what one env family
  needs whatever the compute (Maze2d: a longer horizon and smooth CEM samples; Hopper: the
  termination penalty, the learned fall risk, position-weighted DTW). An env without a preset
  gets the generic one (none of these additions). Register your own with
  :func:`register_env_preset`.

Example:
    >>> import gymnasium as gym, acgym
    >>> from surrogate import DTWILConfig
    >>> env = gym.make("ACIL/Hopper-HM-v0")
    >>> config = DTWILConfig.preset("quick", env, budget=2000)
    >>> config.planner.fall_risk_weight
    10.0
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, fields
from typing import Any

from acgym.errors import ACILError
from surrogate.planning.alignment import PlannerConfig


class ConfigError(ACILError, ValueError):
    """A DTWIL setting of the wrong type or out of range (the message names the field)."""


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
    max_fit_batches: int | None = None
    """Most gradient steps per retraining (None: up to ``epochs`` whole passes). The model goes
    on from the previous fit either way; a cap keeps each refit's cost flat while the history
    grows, where whole passes make it grow with every episode."""

    def __post_init__(self) -> None:
        for name in ("ensemble_size", "hidden", "n_layers", "epochs", "patience",
                     "batch_size"):
            _check_int(f"model.{name}", getattr(self, name), 1)
        _check_number("model.lr", self.lr, low=0.0, low_open=True)
        if self.max_fit_batches is not None:
            _check_int("model.max_fit_batches", self.max_fit_batches, 1)


@dataclass
class DTWILConfig:
    """One DTWIL run.

    Attributes:
        task: the ACIL task id or label (``"ACIL/Maze2d-MB-v0"``, ``"M+B"``) when the run is on
            a registered task; None for a user's own env (pass the env to
            :class:`~surrogate.dtwil.DTWIL`).
        budget: total real environment steps over all alignment episodes (paper: 50K).
        seed: seeds the model, the planner and the env resets.
        episode_cap: an alignment episode stops after ``ceil(episode_cap * T_expert)`` steps at
            the latest (it also stops when the expert trajectory is consumed or the env ends).
        bound: the task's constraint bound (default: the paper's); only with ``task``.
        device: ``"auto"`` (CUDA when available), ``"cpu"`` or ``"cuda[:k]"``.
        planner: MPC settings.
        model: dynamics model settings.
    """

    task: str | None = None
    budget: int = 50_000
    seed: int = 0
    episode_cap: float = 5.0
    bound: float | tuple | None = None
    device: str = "auto"
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    model: ModelConfig = field(default_factory=ModelConfig)

    def __post_init__(self) -> None:
        if self.task is not None:
            from acgym.tasks import get_task

            get_task(self.task)  # UnknownTaskError names the known ones
        _check_int("budget", self.budget, 1)
        _check_int("seed", self.seed, 0)
        _check_number("episode_cap", self.episode_cap, low=0.0, low_open=True)
        if not isinstance(self.device, str) or not (
                self.device in ("auto", "cpu") or self.device.startswith("cuda")):
            raise ConfigError(f"device must be 'auto', 'cpu' or 'cuda[:k]', got {self.device!r}")
        if self.bound is not None and self.task is None:
            raise ConfigError("bound applies to a registered task; for your own env, build its "
                              "constraint with the bound you want")
        validate_planner(self.planner)
        if self.planner.population % self.model.ensemble_size:
            raise ConfigError(
                f"planner.population ({self.planner.population}) must be a multiple of "
                f"model.ensemble_size ({self.model.ensemble_size}): each member propagates "
                "population / ensemble_size candidates (TS-inf)")

    @classmethod
    def from_dict(cls, data: dict) -> DTWILConfig:
        """A config from :func:`dataclasses.asdict`-shaped ``data`` (lists become tuples)."""
        data = dict(data)
        sections = {}
        for name, section in (("planner", PlannerConfig), ("model", ModelConfig)):
            values = dict(data.pop(name, {}) or {})
            known = {f.name for f in fields(section)}
            unknown = sorted(set(values) - known)
            if unknown:
                raise ConfigError(f"unknown {name} setting(s) {unknown}; choose from "
                                  f"{sorted(known)}")
            if isinstance(values.get("state_indices"), list):
                values["state_indices"] = tuple(values["state_indices"])
            sections[name] = section(**values)
        unknown = sorted(set(data) - {f.name for f in fields(cls)})
        if unknown:
            raise ConfigError(f"unknown DTWIL setting(s) {unknown}; choose from "
                              f"{sorted(f.name for f in fields(cls))}")
        if isinstance(data.get("bound"), list):
            data["bound"] = tuple(data["bound"])
        return cls(**data, planner=sections["planner"], model=sections["model"])

    @classmethod
    def preset(cls, profile: str = "quick", env: Any = None, **overrides: Any) -> DTWILConfig:
        """A config from a profile (:data:`PROFILES`), ``env``'s preset (:data:`ENV_PRESETS`;
        the generic one for an env without) and keyword overrides (``planner={...}`` and
        ``model={...}`` update those sections), later ones winning.

        Args:
            profile: ``"quick"``, ``"medium"`` or ``"paper"``.
            env: an env (its base env id picks the preset), an env id, a task label, or None.
        """
        base_id, task = _env_identity(env)
        return _build(profile, base_id, task, overrides)


def _check_int(name: str, value: Any, minimum: int) -> None:
    if not isinstance(value, int) or isinstance(value, bool) or value < minimum:
        raise ConfigError(f"{name} must be an integer >= {minimum}, got {value!r}")


def _check_number(name: str, value: Any, low: float | None = None, high: float | None = None,
                  low_open: bool = False) -> None:
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    if ok and low is not None:
        ok = value > low if low_open else value >= low
    if ok and high is not None:
        ok = value <= high
    if not ok:
        lo = "" if low is None else f"{'>' if low_open else '>='} {low:g}"
        hi = "" if high is None else f"<= {high:g}"
        allowed = " and ".join(x for x in (lo, hi) if x) or "finite"
        raise ConfigError(f"{name} must be a number {allowed}, got {value!r}")


_CHOICES = {"warm_start": ("zeros", "expert"), "objective": ("dtw", "l2"),
            "progression": ("async", "sync"), "action_choice": ("best", "mean"),
            "model_dtype": ("float32", "bfloat16")}


def validate_planner(p: PlannerConfig) -> None:
    """Check every :class:`PlannerConfig` value.

    Raises:
        ConfigError: naming the first bad field and its allowed range.
    """
    for name in ("horizon", "population", "elites", "cem_iterations", "max_advance",
                 "execute_steps", "fall_risk_within"):
        _check_int(f"planner.{name}", getattr(p, name), 1)
    for name in ("keep_elites", "rejection_tries", "erc_horizon"):
        _check_int(f"planner.{name}", getattr(p, name), 0)
    if p.elites > p.population:
        raise ConfigError(f"planner.elites ({p.elites}) must be <= planner.population "
                          f"({p.population})")
    if p.keep_elites > p.elites:
        raise ConfigError(f"planner.keep_elites ({p.keep_elites}) must be <= planner.elites "
                          f"({p.elites})")
    if p.execute_steps > p.horizon:
        raise ConfigError(f"planner.execute_steps ({p.execute_steps}) must be <= "
                          f"planner.horizon ({p.horizon})")
    _check_number("planner.alpha", p.alpha, low=0.0, high=1.0)
    _check_number("planner.erc_beta", p.erc_beta, low=0.0, high=1.0)
    for name in ("noise_beta", "termination_penalty", "terminal_weight", "fall_risk_weight"):
        _check_number(f"planner.{name}", getattr(p, name), low=0.0)
    for name, allowed in _CHOICES.items():
        if getattr(p, name) not in allowed:
            raise ConfigError(f"planner.{name} must be one of {', '.join(allowed)}, got "
                              f"{getattr(p, name)!r}")
    for name in ("cap_std", "expert_candidate", "normalize", "full_segment"):
        if not isinstance(getattr(p, name), bool):
            raise ConfigError(f"planner.{name} must be true or false, got {getattr(p, name)!r}")
    if p.state_indices is not None:
        if not all(isinstance(i, int) and not isinstance(i, bool) and i >= 0
                   for i in p.state_indices) or not p.state_indices:
            raise ConfigError("planner.state_indices must be a non-empty list of observation "
                              f"indices >= 0, got {p.state_indices!r}")


# ---------------------------------------------------------------------- profiles, presets
#: Named compute settings. ``quick``: a few minutes on a laptop CPU (tests, ``acil demo``);
#: ``medium``: about a tenth of the paper planner's cost per step, for the MuJoCo tasks on a
#: 2-core CPU; ``paper``: the PETS-sized planner at the paper's 50K budget.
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

#: Hopper's DTW weights: torso height and angle three times, each joint angle twice.
HOPPER_POSITION_WEIGHTED: tuple[int, ...] = (0, 0, 0, 1, 1, 1, 2, 2, 3, 3, 4, 4, 5, 6, 7, 8, 9, 10)

#: Planner settings one env family needs whatever the profile (applied before the caller's
#: overrides), keyed by base env id; measured in ``docs/design.md`` ("What we tried").
#: Maze2d: control at 100 Hz and, under M+B, a tenth of the expert's force, so a 10-step
#: (0.1 s) lookahead barely tells candidates apart: 50 steps ahead, with iCEM's smooth (beta 2)
#: samples, which drive the weak ball at its bound where white noise averages out.
#: Hopper: 30 steps ahead, a termination penalty of 10 for plans predicted to fall, smooth
#: samples, the DTW counting the pose entries more (the hopper falls when its pose drifts) and
#: the learned fall risk (weight 10, 60 steps ahead), which keeps the hopper up for whole
#: 1000-step alignment episodes.
ENV_PRESETS: dict[str, dict] = {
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
#: The name of the preset an env without one gets (no planner additions).
GENERIC_PRESET = "generic"


def register_env_preset(env_id: str, planner: dict[str, Any]) -> None:
    """Give the env ``env_id`` (its spec id, e.g. ``"Pendulum-v1"``) planner settings of its
    own, applied by :meth:`DTWILConfig.preset` under the caller's overrides.

    Raises:
        ConfigError: a setting :class:`PlannerConfig` does not have.
    """
    known = {f.name for f in fields(PlannerConfig)}
    unknown = sorted(set(planner) - known)
    if unknown:
        raise ConfigError(f"unknown planner setting(s) {unknown}; choose from {sorted(known)}")
    ENV_PRESETS[env_id] = dict(planner)


def _env_identity(env: Any) -> tuple[str | None, str | None]:
    """``(base env id for the preset, task id or None)`` of an env, an id or a label."""
    from acgym.errors import UnknownTaskError
    from acgym.tasks import get_task

    if env is None:
        return None, None
    if isinstance(env, str):
        try:
            spec = get_task(env)
            return spec.base_id, spec.id
        except UnknownTaskError:
            return env, None
    spec_id = getattr(getattr(env, "spec", None), "id", None)
    if spec_id is not None:
        try:
            task = get_task(spec_id)
            return task.base_id, task.id
        except UnknownTaskError:
            return spec_id, None
    return None, None


def _build(profile: str, base_id: str | None, task: str | None, overrides: dict) -> DTWILConfig:
    if profile not in PROFILES:
        raise ConfigError(f"unknown profile {profile!r}; choose from {sorted(PROFILES)}")
    base = json.loads(json.dumps(PROFILES[profile]))
    base.setdefault("planner", {}).update(ENV_PRESETS.get(base_id, {}) if base_id else {})
    for key, value in overrides.items():
        if key in ("planner", "model"):
            base.setdefault(key, {}).update(value or {})
        elif value is not None:
            base[key] = value
    if task is not None:
        base.setdefault("task", task)
    return DTWILConfig.from_dict(base)


def make_config(task: str, profile: str = "paper", **overrides) -> DTWILConfig:
    """A :class:`DTWILConfig` for a registered task: a profile, the task's env preset and
    keyword overrides (nested dicts for ``planner`` and ``model``), later ones winning."""
    from acgym.tasks import get_task

    spec = get_task(task)
    overrides = dict(overrides)
    overrides.setdefault("task", task)
    return _build(profile, spec.base_id, spec.id, overrides)
