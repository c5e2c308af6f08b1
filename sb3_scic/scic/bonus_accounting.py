"""How large SCIC's bonus is next to the extrinsic reward, and where its influence lies.

The paper's alpha sweep only means something if ``alpha * sum_j CI^{ij}`` is a sizeable share of the reward an
agent receives. :class:`BonusAccounting` measures that share on every batch the bonus is added to, and, on tasks
with a view radius (Predator-Prey), splits the batch's CI by whether agent ``i`` is inside agent ``j``'s view,
the situation in which the definition says ``a^i`` can change what ``j`` observes next.
"""

from __future__ import annotations

import dataclasses
import math

import torch as th

#: The columns of a grid run's ``bonus.csv`` (one row per evaluation point).
BONUS_FIELDS = (
    "timesteps",
    "updates",
    "bonus_per_step",
    "extrinsic_per_step",
    "bonus_to_extrinsic",
    "ci_inside_view",
    "ci_outside_view",
)


@dataclasses.dataclass(frozen=True)
class ViewGeometry:
    """
    Where an agent's own position lies in its observation, and how far agents see.

    :param view_radius: an entity is seen when its centre-to-centre distance is ``<= view_radius``
    :param position_start: where an agent's absolute position ``(x, y)`` starts in its observation (MPE's
        layout ``[self_vel, self_pos, ...]``)
    """

    view_radius: float
    position_start: int = 2


def inside_view(observations: th.Tensor, geometry: ViewGeometry) -> th.Tensor:
    """
    Whether agent ``i`` is inside agent ``j``'s view, for every transition and ordered pair.

    :param observations: ``(batch, n_agents, obs_dim)`` joint observations
    :param geometry: the task's view radius and position layout
    :return: ``(batch, n_agents, n_agents)`` booleans, ``[b, i, j]`` true when ``|p_i - p_j| <= view_radius``
        (the diagonal is true; callers mask it)
    """
    start = geometry.position_start
    positions = observations[..., start : start + 2]
    offsets = positions.unsqueeze(2) - positions.unsqueeze(1)
    # Squared distances against the squared radius, as the scenario's own visibility test compares them.
    return (offsets * offsets).sum(dim=-1) <= geometry.view_radius**2


@dataclasses.dataclass(frozen=True)
class BatchAccount:
    """
    The bonus accounting of one batch.

    :param bonus_per_step: ``alpha * sum_{j != i} CI^{ij}``, mean over the batch's transitions and agents
    :param extrinsic_per_step: the batch's mean extrinsic reward (over transitions and agents)
    :param ci_inside_view: mean CI of the (transition, i, j != i) entries with i inside j's view (NaN if none)
    :param ci_outside_view: mean CI of those with i outside j's view (NaN if none)
    :param n_inside: number of entries inside the view
    :param n_outside: number of entries outside the view
    """

    bonus_per_step: float
    extrinsic_per_step: float
    ci_inside_view: float = math.nan
    ci_outside_view: float = math.nan
    n_inside: int = 0
    n_outside: int = 0

    @property
    def bonus_to_extrinsic(self) -> float:
        """The bonus as a share of the extrinsic reward's magnitude (NaN when the extrinsic reward is 0)."""
        return ratio(self.bonus_per_step, abs(self.extrinsic_per_step))


def ratio(numerator: float, denominator: float) -> float:
    """``numerator / denominator``, NaN for a zero denominator."""
    return numerator / denominator if denominator != 0 else math.nan


def account_batch(
    bonus: th.Tensor, rewards: th.Tensor, ci: th.Tensor, observations: th.Tensor, geometry: ViewGeometry | None
) -> BatchAccount:
    """
    The accounting of one scored batch.

    :param bonus: ``(batch, n_agents)`` bonus added to the rewards
    :param rewards: ``(batch, n_agents)`` extrinsic rewards
    :param ci: ``(batch, n_agents, n_agents)`` influence, ``[b, i, j]`` = CI^{ij}, diagonal 0
    :param observations: ``(batch, n_agents, obs_dim)`` the states it was scored in
    :param geometry: the task's view (``None``: no inside/outside split)
    :return: the batch's account
    """
    if geometry is None:
        values = th.stack([bonus.mean(), rewards.mean()]).double().cpu().tolist()
        return BatchAccount(bonus_per_step=values[0], extrinsic_per_step=values[1])
    n_agents = ci.shape[1]
    off_diagonal = ~th.eye(n_agents, dtype=th.bool, device=ci.device)
    inside = inside_view(observations.to(ci.device), geometry) & off_diagonal
    outside = ~inside & off_diagonal
    inside_f, outside_f = inside.to(ci.dtype), outside.to(ci.dtype)
    # One transfer to the host for every number.
    bonus_mean, reward_mean, inside_sum, outside_sum, n_inside, n_outside = (
        th.stack(
            [
                bonus.mean().to(ci.dtype),
                rewards.mean().to(ci.dtype),
                (ci * inside_f).sum(),
                (ci * outside_f).sum(),
                inside_f.sum(),
                outside_f.sum(),
            ]
        )
        .double()
        .cpu()
        .tolist()
    )
    return BatchAccount(
        bonus_per_step=bonus_mean,
        extrinsic_per_step=reward_mean,
        ci_inside_view=ratio(inside_sum, n_inside),
        ci_outside_view=ratio(outside_sum, n_outside),
        n_inside=int(n_inside),
        n_outside=int(n_outside),
    )


class BonusAccounting:
    """
    Running sums of the batch accounts since the last :meth:`pop_interval`, for one row of ``bonus.csv``.

    The interval's ``bonus_to_extrinsic`` is the sum of the per-step bonuses over the sum of the extrinsic
    rewards' magnitudes, and the view split averages over every inside (outside) entry of the interval.
    """

    def __init__(self) -> None:
        self._reset()

    def _reset(self) -> None:
        self.updates = 0
        self.bonus_sum = 0.0
        self.extrinsic_sum = 0.0
        self.abs_extrinsic_sum = 0.0
        self.inside_sum = 0.0
        self.outside_sum = 0.0
        self.n_inside = 0
        self.n_outside = 0

    def add(self, account: BatchAccount) -> None:
        """Add one batch's account."""
        self.updates += 1
        self.bonus_sum += account.bonus_per_step
        self.extrinsic_sum += account.extrinsic_per_step
        self.abs_extrinsic_sum += abs(account.extrinsic_per_step)
        if account.n_inside:
            self.inside_sum += account.ci_inside_view * account.n_inside
            self.n_inside += account.n_inside
        if account.n_outside:
            self.outside_sum += account.ci_outside_view * account.n_outside
            self.n_outside += account.n_outside

    def pop_interval(self) -> dict[str, float]:
        """
        The means over the batches added since the last call, then start a new interval.

        :return: the ``bonus.csv`` columns other than ``timesteps`` (NaN where no batch was added)
        """
        updates = self.updates
        row = {
            "updates": float(updates),
            "bonus_per_step": ratio(self.bonus_sum, updates),
            "extrinsic_per_step": ratio(self.extrinsic_sum, updates),
            "bonus_to_extrinsic": ratio(self.bonus_sum, self.abs_extrinsic_sum) if updates else math.nan,
            "ci_inside_view": ratio(self.inside_sum, self.n_inside),
            "ci_outside_view": ratio(self.outside_sum, self.n_outside),
        }
        self._reset()
        return row
