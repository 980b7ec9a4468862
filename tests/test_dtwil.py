"""DTWIL: ERC, progression on known dynamics, end-to-end Maze2d-MB, resume."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

import acgym.datasets as datasets
from acgym.constraints import Box
from acgym.dtw import batched_dtw
from acgym.errors import ACILError
from surrogate.dtwil import (
    HOPPER_POSITION_WEIGHTED,
    generate_surrogates,
    load_result,
    make_config,
)
from surrogate.export import top_rollouts, write_surrogates
from surrogate.planning.alignment import AlignmentController, AlignmentObjective, PlannerConfig


class IntegratorModel:
    """Known dynamics ``s' = s + a`` in the ensemble's interface (2 members)."""

    ensemble_size, obs_dim = 2, 2
    device = torch.device("cpu")

    def step(self, obs, act, generator=None, deterministic=False):
        return obs + act


def _line_expert(T=30, speed=0.1):
    obs = np.stack([np.arange(T + 1) * speed, np.zeros(T + 1)], axis=1)
    acts = np.tile([speed, 0.0], (T, 1))
    return obs, acts


def test_erc_mixes_exactly():
    box = Box(2, 0.5)
    cfg = PlannerConfig(horizon=4, population=4, elites=2, erc_beta=0.25, erc_horizon=2)
    objective = AlignmentObjective(IntegratorModel(), box, cfg)
    objective.samples_are_feasible = True
    expert = torch.tensor([[0.9, -0.2], [0.1, 0.1], [0.3, 0.3]])
    objective.reset_step(torch.zeros(2), torch.zeros(3, 2), expert)
    samples = torch.full((4, 4, 2), 0.2)
    _, used = objective.rollout(samples, redraw=None)
    proj = box.project(None, expert)
    torch.testing.assert_close(used[:, 0], (0.25 * proj[0] + 0.75 * 0.2).expand(4, 2))
    torch.testing.assert_close(used[:, 1], (0.25 * proj[1] + 0.75 * 0.2).expand(4, 2))
    torch.testing.assert_close(used[:, 2:], samples[:, 2:])  # beyond h_erc: untouched


def _redraw_then_project_whole_batch(c, states, actions, redraw, tries):
    """The rejection step written on the checked API: every round re-checks the whole batch."""
    bad = ~c.is_feasible(states, actions, atol=0.0, validate=False)
    for _ in range(tries):
        if not bool(bad.any()):
            return actions
        actions = actions.clone()
        actions[bad] = redraw(0, int(bad.sum()))
        bad = ~c.is_feasible(states, actions, atol=0.0, validate=False)
    actions = actions.clone()
    actions[bad] = c.project(None if states is None else states[bad], actions[bad],
                             validate=False)
    return actions


def _constraint_case(family):
    """A state-dependent family with ``(states, samples)`` mostly outside its set."""
    from acgym.constraints import L2Groups, MaxPower, Orthoplex

    if family == "orthoplex":
        return Orthoplex(2, (2, 3), 0.5), 2
    if family == "max_power":
        return MaxPower(3, (1, 2, 3), 1.0), 3
    return L2Groups(6, ((0, 1, 2), (3, 4, 5)), (0.5, 0.05)), 6


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("family", ["orthoplex", "max_power", "l2_groups"])
@pytest.mark.parametrize("tries", [0, 1, 3])
def test_rejection_step_rechecks_only_redrawn_rows_with_the_same_result(tries, family, dtype):
    """The objective's rejection sampling re-checks only the rows it redrew, on the constraint's
    row path (float32: the numba kernels on numpy rows; float64: torch); it returns exactly
    (bit for bit, same draws) what redrawing and re-checking the whole batch on the checked
    API's torch forms returns, and every action it returns is feasible."""
    c, act_dim = _constraint_case(family)
    gen = torch.Generator().manual_seed(0)
    states = (torch.randn((200, 4), generator=gen) * 2.0).to(dtype)
    samples = (torch.randn((200, act_dim), generator=gen) * 0.7).clamp(-1.0, 1.0).to(dtype)
    cfg = PlannerConfig(horizon=1, population=200, rejection_tries=tries)
    objective = AlignmentObjective(IntegratorModel(), c, cfg)

    def redraw_from(seed):
        g = torch.Generator().manual_seed(seed)
        return lambda h, k: (torch.randn((k, act_dim), generator=g) * 0.7).clamp(
            -1.0, 1.0).to(dtype)

    obs = states if c.needs_obs else None
    ours = objective._make_feasible(c.gather(states) if c.needs_obs else None, samples.clone(),
                                    0, redraw_from(1))
    reference = _redraw_then_project_whole_batch(c, obs, samples.clone(), redraw_from(1), tries)
    assert ours.dtype == dtype
    assert torch.equal(ours.view(torch.int32 if dtype == torch.float32 else torch.int64),
                       reference.view(torch.int32 if dtype == torch.float32 else torch.int64))
    assert bool(c.is_feasible(obs, ours, atol=1e-6).all())
    assert not bool(c.is_feasible(obs, samples, atol=0.0).all())  # the test redraws


@pytest.mark.parametrize("full_segment", [True, False])
def test_exact_tracking_is_the_minimiser_only_with_the_full_segment(full_segment):
    """Candidates hold ``s_0..s_H``; scored against ``H + 1`` expert states, following the
    expert exactly costs 0 and beats a plan that stops one step short. Against only ``H``
    states (the old off-by-one) the plan that stops short, i.e. lags the expert, is cheaper."""
    obs, acts = _line_expert()
    H = 6
    cfg = PlannerConfig(horizon=H, population=2, elites=1, erc_beta=0.0,
                        full_segment=full_segment)
    ctl = AlignmentController(IntegratorModel(), Box(2, 0.5), obs, acts, cfg, seed=0)
    segment = ctl.target_segment()
    assert len(segment) == H + int(full_segment)
    exact = torch.as_tensor(obs[: H + 1], dtype=torch.float32)
    stops_short = exact.clone()
    stops_short[H] = exact[H - 1]  # the last planned step stands still
    cost = {}
    for name, states in (("exact", exact), ("stops_short", stops_short)):
        z = ctl.objective.normalize(states[None])
        cost[name] = float(batched_dtw(z.numpy(), segment.numpy())[0])
    if full_segment:
        assert cost["exact"] == pytest.approx(0.0, abs=1e-6)
        assert cost["exact"] < cost["stops_short"]
    else:
        assert cost["stops_short"] == pytest.approx(0.0, abs=1e-6)
        assert cost["stops_short"] < cost["exact"]


def _follow(bound: float, steps: int = 15) -> int:
    obs, acts = _line_expert()
    cfg = PlannerConfig(horizon=6, population=64, elites=8, cem_iterations=4, erc_beta=0.0)
    ctl = AlignmentController(IntegratorModel(), Box(2, bound), obs, acts, cfg, seed=0)
    state = obs[0].copy()
    for _ in range(steps):
        action = ctl.act(state)
        assert np.all(np.abs(action) <= bound + 1e-9)
        state = state + action
    return ctl.t_pg


def test_progression_advances_when_the_agent_keeps_up_and_not_when_it_lags():
    assert _follow(bound=0.2, steps=15) >= 12  # can match the expert's pace: t_pg ~ steps
    assert _follow(bound=0.01, steps=15) <= 3  # ten times too slow: stays near the start


def _tiny_config(budget=90, **planner):
    return make_config(
        "ACIL/Maze2d-MB-v0",
        "quick",
        budget=budget,
        seed=3,
        device="cpu",
        planner={"horizon": 5, "population": 20, "elites": 4, "cem_iterations": 2, **planner},
        model={"ensemble_size": 2, "hidden": 16, "n_layers": 1, "epochs": 3},
    )


def _experts(n=2, length=15):
    from acgym.datasets import Trajectory

    demos = list(datasets.load("acil/maze2d-expert-v0").trajectories)[:n]
    return [
        Trajectory(obs=d.obs[: length + 1], acts=d.acts[:length], rews=d.rews[:length])
        for d in demos
    ]


def test_end_to_end_maze_writes_a_feasible_surrogate_dataset(tmp_path):
    torch.set_num_threads(1)
    result = generate_surrogates(_tiny_config(budget=180), _experts(), tmp_path / "run",
                                 progress=False)
    # episodes of 5 x 15 steps, the third cut by the budget: demo 0 twice, demo 1 once
    assert result.state.env_steps == 180 and result.state.iteration == 3
    assert set(result.surrogates) == {0, 1}
    assert all(np.isfinite(result.best_dtw))
    paths = write_surrogates(result, tmp_path, command="test", experts_source="test")
    loaded = datasets.load(paths["hdf5"])  # validates against the recorded constraint
    assert loaded.metadata.kind == "surrogate" and loaded.metadata.task == "M+B"
    acts = np.concatenate([t.acts for t in loaded.trajectories])
    # stored as float32 (the action space's dtype): feasible up to float32 rounding
    assert np.abs(acts).max() <= np.float32(0.1)
    minari = datasets.load(paths["minari"])
    assert len(minari.trajectories) == 2
    assert (tmp_path / "run" / "episodes.csv").read_text().count("\n") == 1 + result.state.iteration

    # the checkpoint gives the same result back, rollouts included
    loaded_run = load_result(tmp_path / "run")
    assert loaded_run.best_dtw == result.best_dtw and len(loaded_run.rollouts) == 3
    for a, b in zip(loaded_run.rollouts, result.rollouts):
        np.testing.assert_array_equal(a.acts, b.acts)
    # top-1 is Algorithm 1's surrogates; top-2 the two lowest-DTW rollouts of each demo (all
    # of demo 1's one)
    assert [(e, d) for e, d, _ in top_rollouts(loaded_run, 1)] == list(enumerate(result.best_dtw))
    for e, _, t in top_rollouts(loaded_run, 1):
        np.testing.assert_array_equal(t.acts, result.surrogates[e].acts)
    top2 = top_rollouts(loaded_run, 2)
    history = result.state.history
    for e in (0, 1):
        mine = sorted(h["dtw"] for h in history if h["expert"] == e)
        assert [d for i, d, _ in top2 if i == e] == mine[:2] and len(mine) == 2 - e
    paths = write_surrogates(loaded_run, tmp_path, command="test", experts_source="test", top_k=2)
    assert paths["hdf5"].name == "surrogate_top2.hdf5"
    top2_data = datasets.load(paths["hdf5"])
    assert len(top2_data.trajectories) == 3 and top2_data.metadata.extra["top_k"] == 2
    assert len(datasets.load(paths["minari"]).trajectories) == 3
    assert len(datasets.load(tmp_path / "surrogate.hdf5").trajectories) == 2  # untouched
    for bad in (0, -1, 1.5):
        with pytest.raises(ACILError, match="top_k must be a positive integer"):
            top_rollouts(loaded_run, bad)
    with pytest.raises(ACILError, match="no DTWIL checkpoint"):
        load_result(tmp_path / "nothing")


def test_resume_equals_uninterrupted(tmp_path):
    torch.set_num_threads(1)
    config, experts = _tiny_config(budget=60), _experts()
    full = generate_surrogates(config, experts, tmp_path / "full", progress=False)
    part = generate_surrogates(
        config, experts, tmp_path / "split", progress=False, max_iterations=1
    )
    assert part.state.iteration == 1
    with pytest.raises(ACILError, match="resume"):
        generate_surrogates(config, experts, tmp_path / "split", progress=False)
    resumed = generate_surrogates(config, experts, tmp_path / "split", progress=False, resume=True)
    assert resumed.state.iteration == full.state.iteration
    assert resumed.best_dtw == full.best_dtw
    for i in full.surrogates:
        np.testing.assert_array_equal(resumed.surrogates[i].acts, full.surrogates[i].acts)
    a = json.loads((tmp_path / "full" / "state.json").read_text())["run"]["history"]
    b = json.loads((tmp_path / "split" / "state.json").read_text())["run"]["history"]
    strip = [{k: v for k, v in h.items() if "seconds" not in k} for h in a]
    assert strip == [{k: v for k, v in h.items() if "seconds" not in k} for h in b]
    with pytest.raises(ACILError, match="already used 60 env steps.*at least 60"):
        generate_surrogates(
            _tiny_config(budget=59), experts, tmp_path / "split", progress=False, resume=True
        )
    with pytest.raises(ACILError, match="another config.*horizon: checkpoint 5, now 6"):
        generate_surrogates(_tiny_config(budget=60, horizon=6), experts, tmp_path / "split",
                            progress=False, resume=True)
    # a larger budget extends the run
    longer = generate_surrogates(_tiny_config(budget=90), experts, tmp_path / "split",
                                 progress=False, resume=True)
    assert longer.state.env_steps == 90 and longer.state.iteration > full.state.iteration


def test_hopper_termination_function_matches_the_env():
    import gymnasium as gym

    from surrogate.planning.termination import hopper_unhealthy, termination_fn

    assert termination_fn("ACIL/HalfCheetah-v0") is None
    assert termination_fn("ACIL/Hopper-v0") is hopper_unhealthy
    env = gym.make("ACIL/Hopper-v0")
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(400):
        obs, _, terminated, _, _ = env.step(rng.uniform(-1, 1, 3))
        assert bool(hopper_unhealthy(torch.as_tensor(obs))) == terminated
        if terminated:
            break
    assert terminated  # random torques topple the hopper within 400 steps
    env.close()


def test_termination_penalty_counts_states_from_the_first_predicted_termination():
    def below_zero(obs):  # "terminates" once the first coordinate is negative
        return obs[..., 0] < 0

    cfg = PlannerConfig(horizon=4, population=2, elites=1, erc_beta=0.0, termination_penalty=3.0)
    objective = AlignmentObjective(IntegratorModel(), Box(2, 1.0), cfg,
                                   termination_fn=below_zero)
    objective.samples_are_feasible = True
    objective.reset_step(torch.zeros(2), torch.zeros(3, 2), None)
    samples = torch.zeros(2, 4, 2)
    samples[0, :, 0] = 0.1                       # never terminates
    samples[1, :, 0] = torch.tensor([0.1, -0.3, 0.5, 0.1])  # s_2 < 0, then recovers: still ended
    states, _ = objective.rollout(samples, redraw=None)
    torch.testing.assert_close(objective.termination_costs(states), torch.tensor([0.0, 9.0]))
    costs_with, _ = objective(samples, redraw=None)
    plain = AlignmentObjective(IntegratorModel(), Box(2, 1.0),
                               PlannerConfig(horizon=4, population=2, elites=1, erc_beta=0.0))
    plain.samples_are_feasible = True
    plain.reset_step(torch.zeros(2), torch.zeros(3, 2), None)
    costs_without, _ = plain(samples, redraw=None)
    torch.testing.assert_close(costs_with - costs_without, torch.tensor([0.0, 9.0]),
                               check_dtype=False)
    with pytest.raises(ACILError, match="termination_penalty"):
        AlignmentObjective(IntegratorModel(), Box(2, 1.0),
                           PlannerConfig(horizon=4, population=2, elites=1,
                                         termination_penalty=-1.0))


def test_task_planner_defaults_sit_between_the_profile_and_the_overrides():
    maze = make_config("M+B", "quick").planner  # Maze2d: TASK_PLANNER_DEFAULTS
    assert (maze.horizon, maze.noise_beta) == (50, 2.0)  # smooth CEM samples
    assert make_config("M+B", "quick", planner={"horizon": 12}).planner.horizon == 12
    assert make_config("HC+B", "quick").planner.horizon == 10  # the profile's own value
    hopper = make_config("H+M", "medium").planner  # Hopper: the best H+B/H+M runs' setting
    assert (hopper.horizon, hopper.termination_penalty, hopper.noise_beta) == (30, 10.0, 2.0)
    assert hopper.state_indices == HOPPER_POSITION_WEIGHTED
    assert (hopper.fall_risk_weight, hopper.fall_risk_within) == (10.0, 60)  # the learned fall risk
    assert hopper.population == 200  # compute settings stay the profile's
    assert make_config("H+B", "medium", planner={"noise_beta": 0.0}).planner.noise_beta == 0.0
    with pytest.raises(ACILError):
        make_config("X+Y", "quick")


def test_unknown_planner_settings_are_named():
    with pytest.raises(ACILError, match="unknown planner setting.*horizn"):
        make_config("M+B", "quick", planner={"horizn": 3})


def test_cli_planner_overrides_parse_json_values():
    from acil.settings import parse_settings as _settings

    assert _settings(["horizon=40", "termination_penalty=10", "objective=l2",
                      "state_indices=[0,1]"], "--planner") == {
        "horizon": 40, "termination_penalty": 10, "objective": "l2", "state_indices": (0, 1)}
    with pytest.raises(ACILError, match="--planner takes KEY=VALUE"):
        _settings(["horizon"], "--planner")


def test_executing_the_cem_mean_follows_the_expert_and_stays_feasible():
    obs, acts = _line_expert()
    cfg = PlannerConfig(horizon=6, population=64, elites=8, cem_iterations=4, erc_beta=0.0,
                        action_choice="mean")
    ctl = AlignmentController(IntegratorModel(), Box(2, 0.2), obs, acts, cfg, seed=0)
    state = obs[0].copy()
    for _ in range(15):
        action = ctl.act(state)
        assert np.all(np.abs(action) <= 0.2 + 1e-9)
        state = state + action
    assert ctl.t_pg >= 12
    with pytest.raises(ACILError, match="action_choice"):
        AlignmentController(IntegratorModel(), Box(2, 0.2), obs, acts,
                            PlannerConfig(horizon=6, population=64, action_choice="median"))


def test_expert_warm_start_fills_the_plan_with_the_aligned_expert_actions():
    """``warm_start="expert"`` starts the CEM mean at ``a_e[0..H-1]`` (clipped to the sampling
    box) and appends ``a_e[t_pg + H - 1]`` after each step; ``"zeros"`` is PETS'."""
    obs, acts = _line_expert(T=20)
    acts = acts + np.linspace(0.0, 0.5, len(acts))[:, None]  # distinct, some above the bound
    H = 5
    cfg = PlannerConfig(horizon=H, population=4, elites=2, cem_iterations=1, erc_beta=0.0,
                        warm_start="expert")
    ctl = AlignmentController(IntegratorModel(), Box(2, 0.3), obs, acts, cfg, seed=0)
    torch.testing.assert_close(ctl._mean, torch.as_tensor(np.clip(acts[:H], -0.3, 0.3),
                                                          dtype=torch.float32))
    ctl.act(obs[0])
    expected_last = np.clip(acts[ctl.t_pg + H - 1], -0.3, 0.3)
    torch.testing.assert_close(ctl._mean[-1], torch.as_tensor(expected_last, dtype=torch.float32))
    zeros = AlignmentController(IntegratorModel(), Box(2, 0.3), obs, acts,
                                PlannerConfig(horizon=H, population=4, elites=2), seed=0)
    assert float(zeros._mean.abs().max()) == 0.0
    with pytest.raises(ACILError, match="warm_start"):
        AlignmentController(IntegratorModel(), Box(2, 0.3), obs, acts,
                            PlannerConfig(horizon=H, population=4, elites=2, warm_start="x"))


def test_terminal_weight_adds_the_last_state_gap_to_the_cost():
    obs, acts = _line_expert()
    H = 4
    samples = torch.full((2, H, 2), 0.05)
    samples[1] = 0.1  # the second plan follows the expert exactly
    costs = {}
    for w in (0.0, 3.0):
        cfg = PlannerConfig(horizon=H, population=2, elites=1, erc_beta=0.0, terminal_weight=w)
        ctl = AlignmentController(IntegratorModel(), Box(2, 0.5), obs, acts, cfg, seed=0)
        ctl.objective.reset_step(torch.as_tensor(obs[0], dtype=torch.float32),
                                 ctl.target_segment(), None)
        states, _ = ctl.objective.rollout(samples, None)
        gap = (ctl.objective.normalize(states)[:, -1] - ctl.target_segment()[-1]).norm(dim=-1)
        costs[w] = ctl.objective(samples, None)[0]
    torch.testing.assert_close(costs[3.0] - costs[0.0], 3.0 * gap.to(costs[0.0].dtype))
    assert float(gap[1]) == pytest.approx(0.0, abs=1e-5) and float(gap[0]) > 0
    with pytest.raises(ACILError, match="terminal_weight"):
        AlignmentController(IntegratorModel(), Box(2, 0.5), obs, acts,
                            PlannerConfig(horizon=H, population=2, elites=1, terminal_weight=-1))


@pytest.mark.parametrize("expert_candidate", [True, False])
def test_the_expert_candidate_is_picked_when_it_tracks_best(expert_candidate):
    """On known dynamics the expert's own plan tracks exactly (cost 0); as a candidate it wins
    against a handful of random samples, and its first action is executed."""
    obs, acts = _line_expert()
    cfg = PlannerConfig(horizon=5, population=4, elites=2, cem_iterations=1, erc_beta=0.0,
                        expert_candidate=expert_candidate)
    ctl = AlignmentController(IntegratorModel(), Box(2, 0.5), obs, acts, cfg, seed=0)
    action = ctl.act(obs[0])
    if expert_candidate:
        np.testing.assert_allclose(action, acts[0], atol=1e-6)
        assert ctl.t_pg == 1
    else:
        assert np.abs(action - acts[0]).max() > 1e-3


def test_candidate_fn_proposals_join_cem_and_win_when_they_track_best():
    """A ``candidate_fn`` proposing the expert's plan (here from the real state and t_pg, as a
    policy rolled out through the model would) is executed when it tracks best; a proposal of
    the wrong shape is refused with our error."""
    obs, acts = _line_expert()
    cfg = PlannerConfig(horizon=5, population=4, elites=2, cem_iterations=1, erc_beta=0.0)
    seen = []

    def propose(state, t_pg):
        seen.append((np.asarray(state).copy(), t_pg))
        return np.asarray(acts[t_pg: t_pg + 5])[None]

    ctl = AlignmentController(IntegratorModel(), Box(2, 0.5), obs, acts, cfg, seed=0,
                              candidate_fn=propose)
    action = ctl.act(obs[0])
    np.testing.assert_allclose(action, acts[0], atol=1e-6)
    assert ctl.t_pg == 1 and seen[0][1] == 0
    np.testing.assert_allclose(seen[0][0], obs[0])
    bad = AlignmentController(IntegratorModel(), Box(2, 0.5), obs, acts, cfg, seed=0,
                              candidate_fn=lambda state, t_pg: np.zeros((1, 4, 2)))
    with pytest.raises(ACILError, match="candidate_fn must return"):
        bad.act(obs[0])
