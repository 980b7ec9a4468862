"""What a comparison grid is: tasks x methods x data x seeds, and one cell-seed of it.

Methods are the learner names of :data:`baselines.LEARNERS` plus ``dtwil``, which *is* ``bc``
trained on the DTWIL surrogate data (so ``dtwil`` always uses ``data="surrogate"`` and shares
its run with ``bc``/``surrogate``; the tables say so).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from acgym.errors import ACILError
from baselines.registry import LEARNERS

#: Every method of a grid: the registered learners (:data:`baselines.registry.LEARNERS`) and
#: ``dtwil`` (BC on the surrogate data).
METHODS = (*LEARNERS, "dtwil")
DATA_KINDS = ("original", "surrogate")
#: Display names (rows of the table), in the table's order.
METHOD_NAMES = {**{name: e.display for name, e in LEARNERS.items()},
                "dtwil": "DTWIL (BC on surrogate)"}
#: Expert dataset of each base env (the "original" data and the ``d_dtw`` reference).
EXPERT_DATASETS = {"ACIL/Maze2d-v0": "acil/maze2d-expert-v0",
                   "ACIL/Hopper-v0": "acil/hopper-expert-v0",
                   "ACIL/HalfCheetah-v0": "acil/halfcheetah-expert-v0",
                   "ACIL/Wipe-v0": "acil/wipe-expert-v0"}
FINAL_SEED_OFFSET = 20_000
RESULT_FILE = "result.json"


@dataclass
class CompareConfig:
    """Everything a grid needs (also the per-run configuration, stored in ``result.json``).

    Attributes:
        tasks: task labels or ids.
        methods: names from :data:`METHODS`.
        data: names from :data:`DATA_KINDS`.
        seeds: learner seeds.
        out: output folder.
        total_timesteps: env-step cap of the online learners (paper: 50K).
        eval_every: env steps between periodic evaluations (online learners).
        eval_episodes: episodes per periodic evaluation.
        final_episodes: episodes of the final evaluation of the best checkpoint.
        bc_epochs: BC epochs (BC and DTWIL), unless ``bc_batches`` is given.
        bc_eval_every: BC epochs between periodic evaluations (with ``bc_batches``: gradient
            steps between them).
        bc_batches: BC gradient steps (None: ``bc_epochs`` epochs).
        validation_seed: periodic-evaluation episode ``k`` resets with ``validation_seed + k``
            for every method and seed (None: ``seed + EVAL_SEED_OFFSET + k``, per learner seed).
        test_seed: final-evaluation episode ``k`` resets with ``test_seed + k`` (None:
            ``FINAL_SEED_OFFSET + 1000 * seed + k``).
        generator: ``"ppo"`` or ``"sac"`` (GAIL, GAIfO, AIRL).
        experts: task label -> expert dataset (id or path), overriding
            :data:`EXPERT_DATASETS`.
        surrogates: task label -> surrogate dataset path.
        surrogate_dir: folder searched for surrogate datasets (see
            :func:`~acil.compare.data.find_surrogate`).
        workers: processes of the local pool (1: run in this process).
        backend: ``"local"`` or ``"ray"``.
        ray_address: Ray cluster address (None: start or join a local one).
        log_formats: SB3 logger formats of each run.
        method_kwargs: method name -> extra constructor kwargs for its learner.
        checkpoint_every: env steps between the checkpoints an interrupted online run
            resumes from (None: at every periodic evaluation, ``eval_every``; 0: none, an
            interrupted run starts over); BC checkpoints at every periodic evaluation unless it
            is 0. See :mod:`acil.compare.execute`.
    """

    tasks: Sequence[str] = ("M+B",)
    methods: Sequence[str] = ("bc",)
    data: Sequence[str] = ("original",)
    seeds: Sequence[int] = (0, 1, 2)
    out: str = "runs/compare"
    total_timesteps: int = 50_000
    eval_every: int = 5_000
    eval_episodes: int = 5
    final_episodes: int = 20
    bc_epochs: int = 50
    bc_eval_every: int = 5
    bc_batches: int | None = None
    validation_seed: int | None = None
    test_seed: int | None = None
    generator: str = "ppo"
    experts: Mapping[str, str] = field(default_factory=dict)
    surrogates: Mapping[str, str] = field(default_factory=dict)
    surrogate_dir: str | None = None
    workers: int = 1
    backend: str = "local"
    ray_address: str | None = None
    log_formats: Sequence[str] = ("csv", "tensorboard")
    method_kwargs: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    checkpoint_every: int | None = None

    def __post_init__(self) -> None:
        import acgym

        self.tasks = [acgym.get_task(t).label for t in self.tasks]
        for m in self.methods:
            if m not in METHODS:
                raise ACILError(f"unknown method {m!r}; choose from {', '.join(METHODS)}")
        for k in self.data:
            if k not in DATA_KINDS:
                raise ACILError(f"unknown data {k!r}; choose from {', '.join(DATA_KINDS)}")
        if self.backend not in ("local", "ray"):
            raise ACILError(f"unknown backend {self.backend!r}; use 'local' or 'ray'")
        if int(self.workers) < 1:
            raise ACILError(f"workers must be >= 1, got {self.workers}")
        if not self.seeds:
            raise ACILError("no seeds given")
        if self.checkpoint_every is not None and (
                isinstance(self.checkpoint_every, bool)
                or not isinstance(self.checkpoint_every, int) or self.checkpoint_every < 0):
            raise ACILError(f"checkpoint_every must be None or an integer >= 0, got "
                            f"{self.checkpoint_every!r}")
        if self.generator not in ("ppo", "sac"):
            raise ACILError(f"unknown generator {self.generator!r}; use 'ppo' or 'sac'")


@dataclass(frozen=True)
class RunSpec:
    """One cell-seed of the grid. ``method`` is the learner (``dtwil`` maps to ``bc``)."""

    task: str
    method: str
    data: str
    seed: int

    @property
    def folder(self) -> str:
        """Relative run folder ``runs/<task>/<method>/<data>/seed<k>``."""
        return f"runs/{self.task.replace('+', '-')}/{self.method}/{self.data}/seed{self.seed}"


def grid(config: CompareConfig) -> list[RunSpec]:
    """The distinct runs of ``config`` (``dtwil`` becomes ``bc`` on surrogate data)."""
    runs: list[RunSpec] = []
    for task in config.tasks:
        for method in config.methods:
            kinds = ["surrogate"] if method == "dtwil" else list(config.data)
            learner = "bc" if method == "dtwil" else method
            for kind in kinds:
                for seed in config.seeds:
                    spec = RunSpec(task, learner, kind, int(seed))
                    if spec not in runs:
                        runs.append(spec)
    return runs


