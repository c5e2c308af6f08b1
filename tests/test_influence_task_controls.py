"""Null controls on the tasks' own data: influence the estimator must not invent.

Transitions of PredatorPrey3 and Line3 under uniform random actions (``sb3_scic.scic.offline``, as
``benchmarks/spurious_influence.py`` collects them). Two situations have a true one-step CI of exactly zero:

- PredatorPrey3 with the recorded actions replaced by independent uniform noise;
- Line3, whose agents never observe each other.

A forward model that fits the finite sample's accidental dependence on the action input reports
influence in both (a plug-in estimate picks up roughly its effective action parameters over the sample
size, per target dimension). Measured with the small budget below (gaussian_kl, 1000 updates of batch
256 on 10,000 transitions, 1000 held-out states): without weight decay of the action input
(``forward_model_weight_decay=0, heldout_fraction=0``, as in the literal preset) the noise actions keep 33 % of
the recorded-action CI and Line3 reports 1.34 times PredatorPrey3's; with one fixed decay
(``heldout_fraction=0``) 13 % and 64 %; with the default, each pair's decay set by validation on held-out
episodes, 3.7 % and 4.1 % (on held-out single transitions instead of episodes, 4.7 % and 28 %). The issue
asks for 20 % on both, the bounds here; a return to the fixed decay fails the Line3 one. The full budget of
``benchmarks/spurious_influence.py`` (20,000 transitions, 2000 updates) is the slow test.
These figures were measured with per-state estimates clipped at zero (``clip_at_zero=True``); gaussian_kl's
controls are the same unclipped at the benchmark's budget (``--label current``). MINE is not tested here:
its floor was that clip (``python -m benchmarks.spurious_influence --diagnose``), and its one-step estimate
needs the benchmark's budget.
"""

from __future__ import annotations

import pytest
import torch as th

from sb3_scic.influence import CausalInfluenceEstimator
from sb3_scic.scic.offline import collect_transitions, off_diagonal_mean, predator_view_mask, train_estimator

PREDATOR_PREY, LINE = "sb3_scic/PredatorPrey3-v0", "sb3_scic/Line3-v0"

N_TRANSITIONS, N_TEST, N_STEPS, BATCH_SIZE = 10_000, 1000, 1000, 256
NOISE_BOUND = 0.2  # the target for noise actions / recorded actions
LINE_BOUND = 0.2  # the target for Line3 / PredatorPrey3

Data = tuple[th.Tensor, th.Tensor, th.Tensor]


@pytest.fixture(scope="module")
def tasks() -> dict[str, tuple[Data, Data]]:
    th.set_num_threads(1)
    return {
        env_id: (collect_transitions(env_id, N_TRANSITIONS, 0), collect_transitions(env_id, N_TEST, 1000))
        for env_id in (PREDATOR_PREY, LINE)
    }


def _with_noise_actions(data: Data, seed: int) -> Data:
    obs, actions, next_obs = data
    noise = th.rand(actions.shape, generator=th.Generator().manual_seed(seed)) * 2 - 1
    return obs, noise, next_obs


def _mean_ci(train_data: Data, test_obs: th.Tensor, n_steps: int = N_STEPS, **kwargs: float) -> tuple[float, th.Tensor]:
    estimator = train_estimator("gaussian_kl", train_data, n_steps, BATCH_SIZE, seed=0, **kwargs)
    ci = estimator.influence(test_obs)
    return off_diagonal_mean(ci), ci


@pytest.fixture(scope="module")
def gaussian_kl_runs(tasks) -> dict[str, tuple[float, th.Tensor]]:
    (pp_train, pp_test), (line_train, line_test) = tasks[PREDATOR_PREY], tasks[LINE]
    return {
        "recorded": _mean_ci(pp_train, pp_test[0]),
        "noise": _mean_ci(_with_noise_actions(pp_train, 1), pp_test[0]),
        "line": _mean_ci(line_train, line_test[0]),
    }


def test_noise_actions_keep_little_influence(gaussian_kl_runs):
    recorded, noise = gaussian_kl_runs["recorded"][0], gaussian_kl_runs["noise"][0]
    assert recorded > 0.002  # the recorded actions do move the other predators' view of the agent
    assert noise <= NOISE_BOUND * recorded


def test_line_reports_less_than_predator_prey(gaussian_kl_runs):
    assert gaussian_kl_runs["line"][0] <= LINE_BOUND * gaussian_kl_runs["recorded"][0]


def test_influence_sits_inside_the_view_radius(tasks, gaussian_kl_runs):
    ci = gaussian_kl_runs["recorded"][1]
    inside = predator_view_mask(tasks[PREDATOR_PREY][1][0])
    outside = ~inside & ~th.eye(3, dtype=th.bool).expand_as(inside)
    for i in range(3):
        for j in range(3):
            if i != j:
                assert ci[inside[:, i, j], i, j].mean() > 10 * ci[outside[:, i, j], i, j].mean()


def test_undecayed_forward_model_fails_the_noise_control(tasks, gaussian_kl_runs):
    # The cause: without weight decay the fit keeps the sample's accidental action dependence.
    pp_train, pp_test = tasks[PREDATOR_PREY]
    noise, _ = _mean_ci(_with_noise_actions(pp_train, 1), pp_test[0], forward_model_weight_decay=0.0, heldout_fraction=0.0)
    assert noise > NOISE_BOUND * gaussian_kl_runs["recorded"][0]
    assert noise > 3 * gaussian_kl_runs["noise"][0]


@pytest.mark.slow
def test_controls_at_the_benchmark_budget():
    # benchmarks/spurious_influence.py's budget: 20,000 transitions, 2000 updates (measured: 0.016, 0.069;
    # 0.116 and 0.671 with one fixed decay).
    th.set_num_threads(1)
    pp_train, line_train = (collect_transitions(env_id, 20_000, 0) for env_id in (PREDATOR_PREY, LINE))
    pp_test, line_test = (collect_transitions(env_id, 2000, 1000)[0] for env_id in (PREDATOR_PREY, LINE))
    recorded, _ = _mean_ci(pp_train, pp_test, n_steps=2000)
    noise, _ = _mean_ci(_with_noise_actions(pp_train, 1), pp_test, n_steps=2000)
    line, _ = _mean_ci(line_train, line_test, n_steps=2000)
    assert noise <= NOISE_BOUND * recorded
    assert line <= LINE_BOUND * recorded


def test_fixed_decay_fails_the_line_control(tasks, gaussian_kl_runs):
    # The cause of Line3's invented CI: with one decay for every pair the action dependence fitted to the
    # training transitions stays (measured: 0.64 of PredatorPrey3's at this budget).
    (pp_train, pp_test), (line_train, line_test) = tasks[PREDATOR_PREY], tasks[LINE]
    recorded, _ = _mean_ci(pp_train, pp_test[0], heldout_fraction=0.0)
    line, _ = _mean_ci(line_train, line_test[0], heldout_fraction=0.0)
    assert line > LINE_BOUND * recorded
    assert line > 2 * gaussian_kl_runs["line"][0]


@pytest.mark.parametrize("decay", [-0.1, float("nan")])
def test_bad_weight_decay_is_rejected(decay):
    with pytest.raises(ValueError, match="forward_model_weight_decay"):
        CausalInfluenceEstimator(3, 16, 2, forward_model_weight_decay=decay, device="cpu")
