"""DTW trajectory alignment: the MPC objective and controller of DTWIL (paper Algorithm 2).

Layers (as mbrl-lib's): :class:`~surrogate.planning.cem.CEMOptimizer` is a pure optimizer;
:class:`AlignmentObjective` turns a batch of sampled action sequences into feasible model
rollouts and scores them against the expert segment; :class:`AlignmentController` owns the
``(H, A)`` warm start, the progression ``t_pg`` and ERC, and returns one action per real step.

Per real step ``t`` with current state ``s_t`` and progression ``t_pg``:

1. CEM samples ``(P, H, A)`` sequences. During the model rollout, every action is made feasible
   *at the predicted state it is applied at*: rejected samples are redrawn from the current CEM
   Gaussian (rejection sampling, ``rejection_tries`` rounds), and what is still infeasible is
   projected exactly (acgym's projection), so no candidate is ever infeasible.
2. ERC: for ``h < h_erc`` the applied action is ``beta * Proj_C(s_h)(a^e_{t_pg + h}) +
   (1 - beta) * a_h``; a convex combination of two feasible actions of a convex set is feasible.
3. The ensemble propagates ``s_0 = s_t`` for ``H`` steps (TS-inf: candidate ``p`` uses member
   ``p mod E``). The candidate sequence ``[s_0, s_1, ..., s_H]`` (``H + 1`` states) is scored by
   DTW against the expert segment ``s_e[t_pg : t_pg + H + 1]`` (also ``H + 1`` states; see
   ``PlannerConfig.full_segment``), both min-max normalised by the
   expert trajectory's range.
   Optionally (``termination_penalty > 0``, off in the paper's setting) every predicted state
   from the first one at which the env's termination function fires adds the penalty, so
   that sequences predicted to fall (Hopper) lose to ones that stay healthy.
4. The first action of the lowest-cost sequence is executed. The progression of that sequence
   (from the warping path against the segment without its final state,
   :func:`acgym.dtw.progression`, first planned state at index 1) advances ``t_pg``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from acgym.constraints import Box, Constraint
from acgym.dtw import MinMaxNormalizer, batched_dtw
from acgym.errors import ACILError
from surrogate.models import ProbabilisticEnsemble
from surrogate.planning.cem import CEMOptimizer
from surrogate.profiling import TIMER


@dataclass
class PlannerConfig:
    """MPC settings (PETS defaults where the paper is silent)."""

    horizon: int = 30
    population: int = 400
    elites: int = 40
    cem_iterations: int = 5
    alpha: float = 0.1
    """CEM momentum."""
    noise_beta: float = 0.0
    """Power-law exponent of CEM's sampling noise along the horizon (0: PETS' white noise;
    2: iCEM's smooth colored noise, ``surrogate.planning.cem.powerlaw_noise``)."""
    keep_elites: int = 0
    """iCEM's elite memory: elites carried into the next CEM iteration, and the previous real
    step's elites (shifted by the executed steps) into the first; 0 (PETS) keeps none."""
    cap_std: bool = True
    """PETS' std cap at half the distance to the nearer action bound; ``False`` only clips the
    samples (iCEM), so actions at a bound keep exploring."""
    warm_start: str = "zeros"
    """Where the CEM mean starts and what fills the horizon's new last steps after a shift:
    ``"zeros"`` (PETS) or ``"expert"``, the expert's actions aligned with the progression
    (``a_e[t_pg + h]``, clipped to the sampling bounds; the rollout still makes every applied
    action feasible)."""
    expert_candidate: bool = False
    """Add the expert's own plan, ``a_e[t_pg .. t_pg + H - 1]`` (clipped to the sampling
    bounds, made feasible along the rollout like every sample), to CEM's first iteration, so
    that the planner never picks a plan its model scores worse than replaying the projected
    expert. False (default) is the paper's sampler."""
    rejection_tries: int = 3
    """Redraw rounds for infeasible samples before the exact projection takes over."""
    erc_beta: float = 0.05
    """ERC weight of the projected expert action (paper's best: 0.05); 0 disables ERC."""
    erc_horizon: int = 5
    """Number of leading planned actions blended with expert actions (paper: 5)."""
    objective: str = "dtw"
    """``"dtw"`` (paper) or ``"l2"`` (step-by-step Euclidean distance, the ablation)."""
    progression: str = "async"
    """``"async"`` (from the warping path, paper) or ``"sync"`` (``t_pg += 1`` every step)."""
    max_advance: int = 1
    """Largest progression per real step in async mode (Algorithm 2 adds at most 1)."""
    normalize: bool = True
    """Min-max normalise states by the expert trajectory's range before DTW (paper)."""
    execute_steps: int = 1
    """Planned actions executed per plan (paper: 1 beats 3 or 5)."""
    state_indices: tuple[int, ...] | None = None
    """Observation entries compared by the objective and the progression (default: all)."""
    action_choice: str = "best"
    """Which plan's first action is executed: ``"best"``, the lowest-cost sampled sequence (the
    paper, section 4), or ``"mean"``, the final CEM mean (PETS / mbrl-lib's
    ``return_mean_elites``), which gives smoother surrogate actions."""
    termination_penalty: float = 0.0
    """Cost added per predicted state at or after a predicted termination (the env's own
    termination function, ``surrogate.planning.termination``); 0 (default, the paper's
    objective) disables it. Only envs that terminate (Hopper) are affected."""
    terminal_weight: float = 0.0
    """Extra cost per unit normalised distance between the plan's last state ``s_H`` and the
    segment's last expert state (a terminal cost, as stabilising MPC uses): it makes plans end
    back on the expert's track instead of drifting off it beyond the horizon; 0 (default, the
    paper's objective) disables it."""
    fall_risk_weight: float = 0.0
    """Cost per unit of learned fall risk summed over the predicted states ``s_1..s_H``
    (``surrogate.models.fall_risk.FallRiskModel``, ``p(terminated within fall_risk_within
    steps | s)``, fitted on the run's own rollouts): a soft termination penalty that sees past
    the horizon. 0 (default, the paper's objective) disables it; only envs that terminate
    (Hopper) are affected."""
    fall_risk_within: int = 60
    """``K`` of the fall risk: how many steps ahead of a state a termination counts."""
    full_segment: bool = True
    """Score the ``H + 1`` candidate states ``s_0..s_H`` against the ``H + 1`` expert states
    ``s_e[t_pg..t_pg+H]`` (inclusive, so a candidate that follows the expert exactly costs 0 and
    both sequences have equal length before the progression drops the final expert state, as
    the paper's appendix describes). ``False`` scores them against only ``H`` expert states:
    then exact tracking is not the minimiser, the cheapest plans lag the expert and the
    progression falls behind (docs/design.md, "What we tried")."""
    model_dtype: str = "float32"
    """Precision of the dynamics network inside the planner: ``"float32"`` or ``"bfloat16"``
    (several times faster on CPUs with AMX/AVX-512-BF16 and on GPUs; see
    ``ProbabilisticEnsemble.predictor``)."""


class AlignmentObjective:
    """Scores CEM samples: feasible model rollouts, ERC, DTW to the expert segment.

    Args:
        model: the dynamics ensemble.
        constraint: the task's action constraint (evaluated on predicted states).
        config: planner settings.
        generator: torch RNG for the model's sampling noise.
    """

    def __init__(self, model: ProbabilisticEnsemble, constraint: Constraint,
                 config: PlannerConfig, generator: torch.Generator | None = None,
                 normalizer=None, termination_fn=None, fall_risk=None):
        from surrogate.config import validate_planner

        validate_planner(config)
        if config.population % model.ensemble_size:
            raise ACILError(f"population ({config.population}) must be a multiple of the "
                            f"ensemble size ({model.ensemble_size}) for TS-inf propagation")
        self.model, self.constraint, self.config = model, constraint, config
        self.generator = generator
        predictor = getattr(model, "predictor", None)
        self._step = predictor(getattr(torch, config.model_dtype)) if predictor else model.step
        self._normalizer = normalizer
        self._termination_fn = termination_fn if config.termination_penalty > 0 else None
        self.fall_risk = fall_risk if config.fall_risk_weight > 0 else None
        #: True when the CEM bounds already are the feasible set (box constraints): the samples
        #: need no rejection step
        self.samples_are_feasible = False
        self.reset_step(None, None, None)

    def reset_step(self, state, segment, expert_actions) -> None:
        """Set the current real state ``(obs_dim,)``, the normalised expert segment ``(m, d)``
        and the projected-at-plan-time expert actions ``(k, A)`` used by ERC."""
        self.state, self.segment, self.expert_actions = state, segment, expert_actions
        self.best_cost, self.best_advance = float("inf"), 0

    def _feasible(self, params, actions: torch.Tensor, h: int, redraw):
        if self.samples_are_feasible:
            return actions
        with TIMER.phase("planning/constraint"):
            return self._make_feasible(params, actions, h, redraw)

    def _make_feasible(self, params, actions: torch.Tensor, h: int, redraw):
        """Rejection sampling, then the exact projection, of ``actions (P, A)`` at the states
        whose constraint parameters are ``params`` (``Constraint.gather``, ``(P, k)`` or
        ``None``). A redraw round re-checks only the rows it redrew: every other row keeps
        its answer."""
        c = self.constraint
        rows = c.as_float32_rows(params, actions)
        if rows is not None:
            return self._make_feasible_float32(c.float32_rows, *rows, h, redraw)
        bad = torch.nonzero(~c.feasible_rows(params, actions)).squeeze(1)
        TIMER.count("constraint/checked", len(actions))
        if len(bad):
            actions = actions.clone()
        for _ in range(self.config.rejection_tries):
            n_bad = len(bad)
            if n_bad == 0:
                return actions
            TIMER.count("constraint/redrawn", n_bad)
            fresh = redraw(h, n_bad)
            actions[bad] = fresh
            rows = None if params is None else params[bad]
            bad = bad[~c.feasible_rows(rows, fresh)]
        if len(bad):
            TIMER.count("constraint/projected", len(bad))
            with TIMER.phase("planning/projection"):
                rows = None if params is None else params[bad]
                actions[bad] = c.project_rows(rows, actions[bad]).to(actions.dtype)
        return actions

    def _make_feasible_float32(self, kernels, params, actions, h: int, redraw):
        """:meth:`_make_feasible` on float32 numpy rows with the constraint's kernels
        (``Constraint.float32_rows``): the same checks, draws and projections, so the same
        bits, without a torch operator per row subset. ``params (P, k)`` or None and
        ``actions (P, A)`` are numpy views; returns a ``(P, A)`` tensor."""
        feasible = kernels.feasible(params, actions)
        TIMER.count("constraint/checked", len(actions))
        bad = np.flatnonzero(~feasible)
        if len(bad) == 0:
            return torch.from_numpy(actions)
        actions = actions.copy()
        for _ in range(self.config.rejection_tries):
            if len(bad) == 0:
                return torch.from_numpy(actions)
            TIMER.count("constraint/redrawn", len(bad))
            fresh = redraw(h, len(bad)).numpy()
            actions[bad] = fresh
            ok = kernels.feasible(None if params is None else params[bad], fresh)
            bad = bad[~ok]
        if len(bad):
            TIMER.count("constraint/projected", len(bad))
            with TIMER.phase("planning/projection"):
                actions[bad] = kernels.project(None if params is None else params[bad],
                                               actions[bad])
        return torch.from_numpy(actions)

    def rollout(self, samples: torch.Tensor, redraw) -> tuple[torch.Tensor, torch.Tensor]:
        """Feasible model rollouts of ``samples (P, H, A)`` from the current state.

        Returns:
            ``states (P, H + 1, obs_dim)`` (index 0 is the real current state) and the actions
            actually applied, ``(P, H, A)``.
        """
        P, H, A = samples.shape
        E = self.model.ensemble_size
        dev = samples.device
        states = torch.empty(P, H + 1, self.model.obs_dim, device=dev)
        states[:, 0] = self.state
        used = torch.empty_like(samples)
        cfg = self.config
        c = self.constraint
        for h in range(H):
            s = states[:, h]
            params = c.gather(s)
            a = self._feasible(params, samples[:, h], h, redraw)
            if cfg.erc_beta > 0 and self.expert_actions is not None and h < min(
                    cfg.erc_horizon, len(self.expert_actions)):
                expert = self.expert_actions[h].expand(P, A)
                with TIMER.phase("planning/projection"):
                    expert = c.project_rows(params, expert).to(a.dtype)
                a = cfg.erc_beta * expert + (1 - cfg.erc_beta) * a
            used[:, h] = a
            with TIMER.phase("planning/model"):
                nxt = self._step(s.view(E, P // E, -1), a.view(E, P // E, -1),
                                 generator=self.generator)
            states[:, h + 1] = nxt.reshape(P, -1)
        return states, used

    def __call__(self, samples: torch.Tensor, redraw):
        states, used = self.rollout(samples, redraw)
        with TIMER.phase("planning/dtw"):
            costs, advance, z = self._alignment_costs(states)
        if self._termination_fn is not None:
            with TIMER.phase("planning/termination"):
                costs = costs + self.termination_costs(states).to(costs.dtype)
        if self.fall_risk is not None:
            with TIMER.phase("planning/termination"):
                risk = self.fall_risk(states[:, 1:]).sum(1)
                costs = costs + self.config.fall_risk_weight * risk.to(costs.dtype)
        if self.config.terminal_weight > 0:
            gap = (z[:, -1] - self.segment[-1]).norm(dim=-1)
            costs = costs + self.config.terminal_weight * gap.to(costs.dtype)
        i = int(torch.argmin(costs))
        if float(costs[i]) < self.best_cost:
            self.best_cost, self.best_advance = float(costs[i]), int(advance[i])
        return costs, used

    def _alignment_costs(self, states: torch.Tensor):
        """DTW (or L2) of normalised ``states (P, H + 1, obs_dim)`` to the segment: costs
        ``(P,)``, progressions ``(P,)`` and the normalised states ``(P, H + 1, d)``."""
        z = self.normalize(states)
        if self.config.objective == "l2":
            m = len(self.segment)
            k = min(m, z.shape[1])
            costs = (z[:, :k] - self.segment[:k]).norm(dim=-1).sum(-1)
            advance = torch.ones(len(costs), dtype=torch.int64)
        elif z.device.type == "cpu":  # the numba kernel beats the torch wavefront on a CPU
            costs, advance = batched_dtw(z.numpy(), self.segment.numpy(),
                                         return_progression=True, first=1)
            costs, advance = torch.from_numpy(costs), torch.from_numpy(advance)
        else:
            costs, advance = batched_dtw(z, self.segment, return_progression=True, first=1)
        return costs, advance, z

    def termination_costs(self, states: torch.Tensor) -> torch.Tensor:
        """``termination_penalty`` times the number of predicted states ``states[:, 1:]`` at or
        after the first predicted termination, ``(P,)``."""
        ended = torch.cumsum(self._termination_fn(states[:, 1:]).int(), dim=1) > 0
        return self.config.termination_penalty * ended.sum(1).float()

    def normalize(self, states: torch.Tensor) -> torch.Tensor:
        """States as the objective compares them (selected entries, min-max normalised)."""
        return self._normalizer(states) if self._normalizer is not None else states


class AlignmentController:
    """Follows one expert trajectory with MPC; call :meth:`act` once per real step.

    Args:
        model: dynamics ensemble (trained).
        constraint: the task's constraint.
        expert_obs: ``(T + 1, obs_dim)`` expert states.
        expert_actions: ``(T, A)`` expert (unconstrained) actions, for ERC.
        config: planner settings.
        seed: seeds the CEM sampler and the model noise.
        termination_fn: the env's termination function on observations (used only with
            ``config.termination_penalty > 0``; see ``surrogate.planning.termination``).
        candidate_fn: optional ``candidate_fn(obs (obs_dim,), t_pg) -> (k, H, A)`` action
            sequences that join CEM's first iteration at every real step (a policy-guided
            planner's proposals, e.g. a policy rolled out through the model; made feasible
            along the rollout like every sample). None (default) is the paper's sampler.
        fall_risk: optional ``fall_risk(states (..., obs_dim)) -> (...)`` probabilities of a
            termination soon after each state (``FallRiskModel.probability``), used only with
            ``config.fall_risk_weight > 0``.
    """

    def __init__(self, model: ProbabilisticEnsemble, constraint: Constraint,
                 expert_obs: np.ndarray, expert_actions: np.ndarray, config: PlannerConfig,
                 seed: int = 0, termination_fn=None, candidate_fn=None, fall_risk=None):
        dev = model.device
        self.config, self.constraint = config, constraint
        self.generator = torch.Generator(device=dev).manual_seed(seed)
        self.expert_obs = torch.as_tensor(expert_obs, dtype=torch.float32, device=dev)
        self.expert_actions = torch.as_tensor(expert_actions, dtype=torch.float32, device=dev)
        obs_dim = self.expert_obs.shape[1]
        idx = torch.as_tensor(config.state_indices if config.state_indices is not None
                              else range(obs_dim), device=dev)
        low = torch.zeros(obs_dim, device=dev)
        scale = torch.ones(obs_dim, device=dev)
        if config.normalize:
            norm = MinMaxNormalizer.fit(np.asarray(expert_obs, dtype=np.float64))
            low = torch.as_tensor(norm.low, dtype=torch.float32, device=dev)
            scale = torch.as_tensor(norm.scale, dtype=torch.float32, device=dev)
        low, scale = low[idx], scale[idx]

        def normalizer(x: torch.Tensor) -> torch.Tensor:
            """``(..., obs_dim)`` -> ``(..., len(state_indices))`` min-max normalised."""
            return (x.index_select(-1, idx) - low) * scale

        self.objective = AlignmentObjective(model, constraint, config, self.generator,
                                            normalizer, termination_fn, fall_risk)
        lower, upper = -1.0, 1.0
        if isinstance(constraint, Box):
            # the feasible set is the sampling box itself: sample inside it, no rejection
            upper = torch.as_tensor(np.minimum(constraint.bound, 1.0), dtype=torch.float32)
            lower = -upper
            self.objective.samples_are_feasible = True
        self.cem = CEMOptimizer(config.population, config.elites, config.cem_iterations,
                                config.alpha, lower, upper, device=dev, generator=self.generator,
                                noise_beta=config.noise_beta, keep_elites=config.keep_elites,
                                cap_std=config.cap_std)
        self._elites: torch.Tensor | None = None
        self.t_pg = 0
        self._mean = self._initial_actions(0, config.horizon)
        self.candidate_fn = candidate_fn
        self._queue: list[np.ndarray] = []

    def _initial_actions(self, start: int, length: int) -> torch.Tensor:
        """``(length, A)`` actions for steps ``start..start + length - 1`` of a fresh plan:
        zeros, or (``warm_start="expert"``) :meth:`_expert_actions`."""
        if self.config.warm_start == "zeros" or len(self.expert_actions) == 0:
            return torch.zeros(length, self.constraint.act_dim, device=self.expert_actions.device)
        return self._expert_actions(start, length)

    def _expert_actions(self, start: int, length: int) -> torch.Tensor:
        """The expert's actions ``a_e[start .. start + length - 1]`` ``(length, A)``, clipped to
        the sampling bounds, the last one repeated past the end of the demo."""
        dev = self.expert_actions.device
        idx = torch.arange(start, start + length, device=dev).clamp_max(
            len(self.expert_actions) - 1)
        acts = self.expert_actions[idx]
        return torch.maximum(torch.minimum(acts, self.cem.upper.to(dev)), self.cem.lower.to(dev))

    @property
    def done(self) -> bool:
        """Whether the expert trajectory is consumed (progression reached its last state)."""
        return self.t_pg >= len(self.expert_obs) - 1

    def target_segment(self) -> torch.Tensor:
        """The normalised expert states the next plan is scored against, ``(m, d)``:
        ``s_e[t_pg : t_pg + H + 1]`` (``H`` states with ``full_segment=False``), shorter at the
        end of the expert trajectory."""
        cfg = self.config
        end = min(self.t_pg + cfg.horizon + int(cfg.full_segment), len(self.expert_obs))
        return self.objective.normalize(self.expert_obs[self.t_pg: end])

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Plan from the real state ``obs (obs_dim,)``; return the action to execute ``(A,)``
        (feasible at ``obs``) and advance the progression."""
        with TIMER.phase("planning/controller"):
            return self._act(obs)

    def _act(self, obs: np.ndarray) -> np.ndarray:
        if self._queue:  # k-step execution: planned at predicted states, made feasible here
            c = self.constraint
            with TIMER.phase("planning/projection"):
                return c.project(obs if c.needs_obs else None, self._queue.pop(0))
        cfg = self.config
        dev = self._mean.device
        state = torch.as_tensor(obs, dtype=torch.float32, device=dev)
        segment = self.target_segment()
        erc = self.expert_actions[self.t_pg: self.t_pg + cfg.erc_horizon]
        self.objective.reset_step(state, segment, erc if len(erc) else None)
        candidates = self._elites
        if cfg.expert_candidate:
            plan = self._expert_actions(self.t_pg, cfg.horizon)[None]
            candidates = plan if candidates is None else torch.cat([plan, candidates])
        if self.candidate_fn is not None:
            extra = torch.as_tensor(self.candidate_fn(obs, self.t_pg), dtype=torch.float32,
                                    device=dev)
            if extra.dim() != 3 or extra.shape[1:] != self._mean.shape:
                raise ACILError(f"candidate_fn must return (k, {cfg.horizon}, "
                                f"{self._mean.shape[1]}) action sequences, got "
                                f"{tuple(extra.shape)}")
            candidates = extra if candidates is None else torch.cat([extra, candidates])
        result = self.cem.optimize(self.objective, self._mean, candidates)
        chosen = result.mean if cfg.action_choice == "mean" else result.best_actions
        plan = chosen.double().cpu().numpy()
        # the first action was made feasible at the predicted s_0, which is the real state (the
        # CEM mean is a convex mix of such actions and the previous mean); re-project in
        # float64 so that float32 rounding cannot leave it a hair outside
        first = plan[: cfg.execute_steps]
        c = self.constraint
        with TIMER.phase("planning/projection"):
            first[0] = c.project(obs if c.needs_obs else None, first[0])
        self._queue = [a for a in first[1:]]
        k = cfg.execute_steps
        shifted = result.mean[k:]
        if cfg.keep_elites:  # shifted like the mean; the new last steps repeat the old last
            elites = result.elites[: cfg.keep_elites]
            self._elites = torch.cat([elites[:, k:], elites[:, -1:].expand(-1, k, -1)], dim=1)
        if cfg.progression == "sync":
            advance = k
        else:
            advance = min(self.objective.best_advance, cfg.max_advance) if k == 1 else \
                self.objective.best_advance
        self.t_pg = min(self.t_pg + advance, len(self.expert_obs) - 1)
        # warm start: the CEM mean shifted by the executed steps, new last steps appended
        self._mean = torch.cat([shifted, self._initial_actions(self.t_pg + cfg.horizon - k, k)])
        return first[0]
