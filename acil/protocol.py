"""Benchmark protocols as files: everything a result cell depends on, versioned and hashed.

A protocol (``acil/protocols/table1.toml``) declares the tasks, methods, data kinds and seeds of
a grid; the env-step budget of every online method and of DTWIL's surrogate generation; BC's
gradient steps; the DTWIL preset of each env family, with every addition to the paper's
algorithm and every reduction of its planner listed; how checkpoints are chosen (validation
starts) and where the reported numbers come from (held-out test starts); and the metrics.
A change to any of it is a new protocol ``version``: results of two versions never pool
(:mod:`acil.reproduce` refuses an output folder that holds cells of another version).

Validation and test starts are reset seeds: validation episode ``k`` of any method resets with
``validation_seed + k``, test episode ``k`` with ``test_seed + k``. The two ranges are
disjoint from each other and from the seeds the expert demos were collected with, and the test
starts choose nothing: not a checkpoint, not a setting. (:func:`check_held_out` checks the
demos' recorded reset seeds against both ranges.)

Example:
    >>> from acil.protocol import load_protocol
    >>> protocol = load_protocol("table1")           # a shipped name or a .toml path
    >>> protocol.version
    'table1-v1'
    >>> protocol.dtwil_config("M+B", seed=0).planner.horizon
    50
"""

from __future__ import annotations

import hashlib
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from acgym.errors import ACILError, UnknownTaskError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

#: Folder of the shipped protocols (``acil/protocols/NAME.toml``).
PROTOCOL_DIR = Path(__file__).resolve().parent / "protocols"
#: Base env of each family name used in a protocol's per-family sections.
FAMILIES = {"maze2d": "ACIL/Maze2d-v0", "hopper": "ACIL/Hopper-v0",
            "halfcheetah": "ACIL/HalfCheetah-v0", "wipe": "ACIL/Wipe-v0"}
#: The data kinds a learner can be trained on.
DATA_KINDS = ("original", "surrogate")
#: Keys of the ``[evaluation]`` table (and of its per-family overrides).
EVALUATION_KEYS = ("validation_seed", "validation_episodes", "test_seed", "test_episodes",
                   "eval_every", "bc_eval_every")


class ProtocolError(ACILError):
    """A protocol file that does not parse or declares something invalid."""


@dataclass(frozen=True)
class Evaluation:
    """Where and how often a task's policies are evaluated.

    Attributes:
        validation_seed: validation episode ``k`` resets with ``validation_seed + k``.
        validation_episodes: episodes per validation evaluation (checkpoint choice).
        test_seed: test episode ``k`` resets with ``test_seed + k``.
        test_episodes: episodes of the reported evaluation of the chosen checkpoint.
        eval_every: online learners: env steps between validation evaluations.
        bc_eval_every: BC: gradient steps between validation evaluations.
    """

    validation_seed: int
    validation_episodes: int
    test_seed: int
    test_episodes: int
    eval_every: int
    bc_eval_every: int


@dataclass(frozen=True)
class DTWILPreset:
    """DTWIL's settings for one env family, as the protocol declares them.

    Attributes:
        family: ``maze2d``, ``hopper``, ``halfcheetah`` or ``wipe``.
        profile: the :data:`surrogate.dtwil.PROFILES` entry the settings start from.
        planner: :class:`~surrogate.planning.alignment.PlannerConfig` settings over it.
        model: :class:`~surrogate.dtwil.ModelConfig` settings over it.
        episode_cap: alignment episode cap in expert lengths (None: the default).
        additions: what this preset adds to the paper's algorithm, one line each.
        reductions: where it is smaller than the paper's (PETS-sized) planner, one line each.
    """

    family: str
    profile: str
    planner: Mapping[str, Any]
    model: Mapping[str, Any]
    episode_cap: float | None
    additions: tuple[str, ...]
    reductions: tuple[str, ...]


@dataclass(frozen=True)
class Protocol:
    """A parsed, validated protocol file (see the module docstring).

    Attributes:
        version: e.g. ``"table1-v1"``; cells of two versions never pool.
        title: one line saying what the protocol is for.
        path: the file it was read from.
        sha256: hash of the file's bytes (stored with every cell).
        tasks: task labels (``"M+B"``, ...), in table order.
        methods: learner names (:data:`baselines.registry.LEARNERS`); ``bc`` on the original
            data is projected BC and on the surrogate data DTWIL+BC.
        data: data kinds the learners train on.
        seeds: seeds of every method and of DTWIL.
        env_steps: budget of every online learner and of DTWIL's surrogate generation.
        bc_batches: BC's gradient steps.
        learners: learner name -> constructor settings beyond the registry's.
        dtwil: family -> :class:`DTWILPreset`.
        raw: the parsed TOML.
    """

    version: str
    title: str
    path: Path
    sha256: str
    tasks: tuple[str, ...]
    methods: tuple[str, ...]
    data: tuple[str, ...]
    seeds: tuple[int, ...]
    env_steps: int
    bc_batches: int
    learners: Mapping[str, Mapping[str, Any]]
    dtwil: Mapping[str, DTWILPreset]
    raw: Mapping[str, Any] = field(repr=False)
    _evaluation: Mapping[str, Evaluation] = field(repr=False, default_factory=dict)

    # ------------------------------------------------------------------ per task
    def family(self, task: str) -> str:
        """The env family (``maze2d``, ...) of ``task``."""
        import acgym

        base = acgym.get_task(task).base_id
        return next(name for name, bid in FAMILIES.items() if bid == base)

    def evaluation(self, task: str) -> Evaluation:
        """The evaluation settings of ``task`` (its family's overrides applied)."""
        return self._evaluation[self.family(task)]

    def preset(self, task: str) -> DTWILPreset:
        """The DTWIL preset of ``task``'s family.

        Raises:
            ProtocolError: the protocol declares none for that family.
        """
        family = self.family(task)
        if family not in self.dtwil:
            raise ProtocolError(f"protocol {self.version} has no [dtwil.{family}] preset for "
                                f"task {task}; add one")
        return self.dtwil[family]

    def dtwil_config(self, task: str, seed: int, device: str = "auto"):
        """The full :class:`~surrogate.dtwil.DTWILConfig` of DTWIL on ``task`` with ``seed``."""
        from surrogate.dtwil import make_config

        preset = self.preset(task)
        overrides: dict[str, Any] = {"budget": self.env_steps, "seed": int(seed),
                                     "device": device, "planner": dict(preset.planner),
                                     "model": dict(preset.model)}
        if preset.episode_cap is not None:
            overrides["episode_cap"] = preset.episode_cap
        return make_config(task, preset.profile, **overrides)

    def learner_settings(self, method: str) -> dict[str, Any]:
        """Constructor settings of ``method`` beyond the registry's defaults."""
        return dict(self.learners.get(method, {}))

    @property
    def needs_surrogates(self) -> bool:
        """Whether any cell trains on DTWIL's surrogate data."""
        return "surrogate" in self.data


# ---------------------------------------------------------------------- loading
def _require(table: Mapping[str, Any], key: str, kind: type | tuple, where: str) -> Any:
    if key not in table:
        raise ProtocolError(f"{where}: missing {key!r}")
    value = table[key]
    if not isinstance(value, kind) or isinstance(value, bool) and kind is not bool:
        names = kind.__name__ if isinstance(kind, type) else " or ".join(k.__name__ for k in kind)
        raise ProtocolError(f"{where}: {key!r} must be {names}, got {value!r}")
    return value


def _positive_int(table: Mapping[str, Any], key: str, where: str, minimum: int = 1) -> int:
    value = _require(table, key, int, where)
    if value < minimum:
        raise ProtocolError(f"{where}: {key!r} must be >= {minimum}, got {value}")
    return int(value)


def _str_list(table: Mapping[str, Any], key: str, where: str) -> tuple[str, ...]:
    values = _require(table, key, list, where)
    if not values:
        raise ProtocolError(f"{where}: {key!r} is empty; list at least one")
    if not all(isinstance(v, str) for v in values):
        raise ProtocolError(f"{where}: {key!r} must be a list of strings, got {values!r}")
    if len(set(values)) != len(values):
        raise ProtocolError(f"{where}: {key!r} lists a name twice: {values!r}")
    return tuple(values)


def _evaluations(raw: Mapping[str, Any], where: str) -> dict[str, Evaluation]:
    table = dict(_require(raw, "evaluation", dict, where))
    overrides = table.pop("family", {})
    base = {}
    for key in EVALUATION_KEYS:
        base[key] = _positive_int(table, key, f"{where} [evaluation]",
                                  minimum=0 if key.endswith("_seed") else 1)
    unknown = sorted(set(table) - set(EVALUATION_KEYS))
    if unknown:
        raise ProtocolError(f"{where} [evaluation]: unknown key(s) {unknown}; known: "
                            f"{list(EVALUATION_KEYS)}")
    if not isinstance(overrides, dict) or not set(overrides) <= set(FAMILIES):
        raise ProtocolError(f"{where} [evaluation.family]: families must be among "
                            f"{sorted(FAMILIES)}, got {sorted(overrides)}")
    out = {}
    for family in FAMILIES:
        values = dict(base)
        extra = overrides.get(family, {})
        unknown = sorted(set(extra) - set(EVALUATION_KEYS))
        if unknown:
            raise ProtocolError(f"{where} [evaluation.family.{family}]: unknown key(s) "
                                f"{unknown}; known: {list(EVALUATION_KEYS)}")
        for key in extra:
            values[key] = _positive_int(extra, key, f"{where} [evaluation.family.{family}]",
                                        minimum=0 if key.endswith("_seed") else 1)
        ev = Evaluation(**values)
        v = range(ev.validation_seed, ev.validation_seed + ev.validation_episodes)
        t = range(ev.test_seed, ev.test_seed + ev.test_episodes)
        if v.start < t.stop and t.start < v.stop:
            raise ProtocolError(f"{where}: {family} validation starts {v.start}..{v.stop - 1} "
                                f"overlap the test starts {t.start}..{t.stop - 1}; the test "
                                "starts must be held out")
        out[family] = ev
    return out


def _presets(raw: Mapping[str, Any], where: str) -> dict[str, DTWILPreset]:
    from dataclasses import fields

    from surrogate.dtwil import PROFILES, ModelConfig
    from surrogate.planning.alignment import PlannerConfig

    table = raw.get("dtwil", {})
    if not isinstance(table, dict):
        raise ProtocolError(f"{where}: [dtwil] must be a table of per-family presets")
    unknown = sorted(set(table) - set(FAMILIES))
    if unknown:
        raise ProtocolError(f"{where}: unknown DTWIL family {unknown}; use {sorted(FAMILIES)}")
    planner_keys = {f.name for f in fields(PlannerConfig)}
    model_keys = {f.name for f in fields(ModelConfig)}
    out = {}
    for family, section in table.items():
        at = f"{where} [dtwil.{family}]"
        profile = _require(section, "profile", str, at)
        if profile not in PROFILES:
            raise ProtocolError(f"{at}: unknown profile {profile!r}; choose from "
                                f"{sorted(PROFILES)}")
        planner = dict(section.get("planner", {}))
        model = dict(section.get("model", {}))
        for name, values, known in (("planner", planner, planner_keys),
                                    ("model", model, model_keys)):
            bad = sorted(set(values) - known)
            if bad:
                raise ProtocolError(f"{at}: unknown {name} setting(s) {bad}; choose from "
                                    f"{sorted(known)}")
        extra = sorted(set(section) - {"profile", "planner", "model", "episode_cap",
                                       "additions", "reductions"})
        if extra:
            raise ProtocolError(f"{at}: unknown key(s) {extra}")
        cap = section.get("episode_cap")
        if cap is not None and (not isinstance(cap, (int, float)) or cap <= 0):
            raise ProtocolError(f"{at}: episode_cap must be a number > 0, got {cap!r}")
        out[family] = DTWILPreset(
            family=family, profile=profile, planner=planner, model=model,
            episode_cap=None if cap is None else float(cap),
            additions=tuple(section.get("additions", ())),
            reductions=tuple(section.get("reductions", ())))
    return out


def resolve_protocol_path(name_or_path: str | Path) -> Path:
    """A shipped protocol's file (``"table1"`` -> ``acil/protocols/table1.toml``) or a path.

    Raises:
        ProtocolError: neither exists (the message lists the shipped ones).
    """
    path = Path(name_or_path)
    if path.suffix != ".toml":
        shipped = PROTOCOL_DIR / f"{name_or_path}.toml"
        if shipped.exists():
            return shipped
    if path.exists():
        return path
    names = ", ".join(sorted(p.stem for p in PROTOCOL_DIR.glob("*.toml")))
    raise ProtocolError(f"no protocol {str(name_or_path)!r}: give a .toml file or one of the "
                        f"shipped protocols ({names})")


def load_protocol(name_or_path: str | Path) -> Protocol:
    """Read and validate a protocol file (see :class:`Protocol`).

    Raises:
        ProtocolError: the file does not parse, or a value is missing, of the wrong type, out
            of range, or names an unknown task, method, data kind, family or setting.
    """
    import acgym
    from baselines.registry import LEARNERS

    path = resolve_protocol_path(name_or_path)
    data = path.read_bytes()
    where = path.name
    try:
        raw = tomllib.loads(data.decode())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ProtocolError(f"{path}: not valid TOML ({exc})") from None
    version = _require(raw, "version", str, where)
    if not version.strip():
        raise ProtocolError(f"{where}: 'version' is empty")
    tasks = []
    for task in _str_list(raw, "tasks", where):
        try:
            tasks.append(acgym.get_task(task).label)
        except UnknownTaskError as exc:
            raise ProtocolError(f"{where}: {exc}") from None
    methods = _str_list(raw, "methods", where)
    bad = [m for m in methods if m not in LEARNERS]
    if bad:
        raise ProtocolError(f"{where}: unknown method(s) {bad}; choose from "
                            f"{', '.join(LEARNERS)}")
    data_kinds = _str_list(raw, "data", where)
    bad = [d for d in data_kinds if d not in DATA_KINDS]
    if bad:
        raise ProtocolError(f"{where}: unknown data kind(s) {bad}; choose from "
                            f"{', '.join(DATA_KINDS)}")
    seeds = _require(raw, "seeds", list, where)
    if not seeds:
        raise ProtocolError(f"{where}: 'seeds' is empty; list at least one seed")
    if not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in seeds) \
            or len(set(seeds)) != len(seeds):
        raise ProtocolError(f"{where}: 'seeds' must be distinct integers >= 0, got {seeds!r}")
    budget = _require(raw, "budget", dict, where)
    learners = raw.get("learners", {})
    if not isinstance(learners, dict) or not set(learners) <= set(LEARNERS):
        raise ProtocolError(f"{where}: [learners] may only hold settings of "
                            f"{', '.join(LEARNERS)}, got {sorted(learners)}")
    presets = _presets(raw, where)
    protocol = Protocol(
        version=version, title=str(raw.get("title", "")), path=path,
        sha256=hashlib.sha256(data).hexdigest(), tasks=tuple(tasks), methods=methods,
        data=data_kinds, seeds=tuple(int(s) for s in seeds),
        env_steps=_positive_int(budget, "env_steps", f"{where} [budget]"),
        bc_batches=_positive_int(budget, "bc_batches", f"{where} [budget]"),
        learners={k: dict(v) for k, v in learners.items()}, dtwil=presets, raw=raw,
        _evaluation=_evaluations(raw, where))
    if protocol.needs_surrogates:
        for task in protocol.tasks:
            protocol.preset(task)  # every task with surrogate data needs a DTWIL preset
    return protocol


def describe(protocol: Protocol, tasks: Sequence[str] | None = None) -> str:
    """Markdown: the protocol's budget, evaluation and per-family DTWIL presets with their
    additions and reductions (the header of the results page)."""
    lines = [f"Protocol `{protocol.version}` (`{protocol.path.name}`, sha256 "
             f"`{protocol.sha256[:12]}`): {protocol.title}", "",
             f"- budget: {protocol.env_steps:,} env steps for every online learner and for "
             f"DTWIL's surrogate generation; BC {protocol.bc_batches:,} gradient steps",
             f"- seeds {', '.join(map(str, protocol.seeds))}; methods "
             f"{', '.join(protocol.methods)} on {' and '.join(protocol.data)} data"]
    families = sorted({protocol.family(t) for t in (tasks or protocol.tasks)})
    for family in families:
        ev = protocol._evaluation[family]
        lines.append(f"- {family}: checkpoints chosen on {ev.validation_episodes} validation "
                     f"starts (reset seeds {ev.validation_seed}+k), reported on "
                     f"{ev.test_episodes} held-out test starts (reset seeds {ev.test_seed}+k)")
        preset = protocol.dtwil.get(family)
        if preset is not None:
            settings = ", ".join(f"{k}={v}" for k, v in {**preset.planner}.items())
            lines.append(f"  - DTWIL: profile `{preset.profile}`, planner {settings or '-'}")
            lines += [f"  - addition: {a}" for a in preset.additions]
            lines += [f"  - reduction: {r}" for r in preset.reductions]
    return "\n".join(lines) + "\n"


def check_held_out(protocol: Protocol, task: str, demo_seeds: Sequence[int | None]) -> None:
    """Refuse validation or test starts that reuse a demo's reset seed.

    Args:
        demo_seeds: the recorded reset seed of each expert demo of ``task`` (None: unknown).

    Raises:
        ProtocolError: naming the demo seed and the range it falls in.
    """
    ev = protocol.evaluation(task)
    ranges = {"validation": range(ev.validation_seed, ev.validation_seed
                                  + ev.validation_episodes),
              "test": range(ev.test_seed, ev.test_seed + ev.test_episodes)}
    for seed in demo_seeds:
        for name, r in ranges.items():
            if seed is not None and seed in r:
                raise ProtocolError(f"{protocol.path.name}: {task} {name} start {seed} is the "
                                    f"reset seed of an expert demo; move {name}_seed so that "
                                    f"{r.start}..{r.stop - 1} holds no demo start")
