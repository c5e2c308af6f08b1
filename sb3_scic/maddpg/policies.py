"""Decentralised actors and centralised critics of MADDPG, all agents in one batched module."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import PyTorchObs, Schedule
from torch import nn
from torch.nn import functional as F

from sb3_scic.common.batched_mlp import BatchedMLP
from sb3_scic.common.validation import choice, real
from sb3_scic.maddpg.joint_spaces import JointSpec, joint_spec


def _agent_id_features(n_agents: int, batch_shape: tuple[int, ...], device: th.device) -> th.Tensor:
    """One-hot agent ids broadcast to ``(n_agents, *batch_shape, n_agents)``, the input of shared networks."""
    eye = th.eye(n_agents, device=device)
    return eye.view(n_agents, *([1] * len(batch_shape)), n_agents).expand(n_agents, *batch_shape, n_agents)


class MultiAgentActor(nn.Module):
    """
    The N decentralised actors mu_i(o_i): agent i's output depends only on row i of the observation.

    :param n_agents: number of agents
    :param obs_dim: observation size of one agent
    :param out_dim: action size (Box) or number of choices (logits, ``MultiDiscrete``)
    :param net_arch: hidden layer sizes
    :param activation_fn: activation function
    :param share_parameters: one network for every agent, told apart by a one-hot agent id input
    :param squash: apply tanh (Box actions in [-1, 1]); logits are returned unsquashed otherwise
    """

    optimizer: th.optim.Optimizer

    def __init__(
        self,
        n_agents: int,
        obs_dim: int,
        out_dim: int,
        net_arch: list[int],
        activation_fn: type[nn.Module] = nn.ReLU,
        share_parameters: bool = False,
        squash: bool = True,
    ) -> None:
        super().__init__()
        self.n_agents = n_agents
        self.share_parameters = share_parameters
        self.squash = squash
        in_dim = obs_dim + (n_agents if share_parameters else 0)
        self.mlp = BatchedMLP(1 if share_parameters else n_agents, in_dim, out_dim, net_arch, activation_fn)

    def preactivation(self, obs: th.Tensor, unhooked: bool = False) -> th.Tensor:
        """
        :param obs: ``(batch, n_agents, obs_dim)``
        :param unhooked: run the layers through :meth:`BatchedMLP.forward_unhooked` (same values, no hooks)
        :return: ``(batch, n_agents, out_dim)`` before the tanh (the logits for discrete actions)
        """
        mlp = self.mlp.forward_unhooked if unhooked else self.mlp
        x = obs.transpose(0, 1)  # (n_agents, batch, obs_dim)
        if self.share_parameters:
            x = th.cat([x, _agent_id_features(self.n_agents, x.shape[1:2], x.device)], dim=-1)
            out = mlp(x.reshape(1, -1, x.shape[-1])).reshape(self.n_agents, obs.shape[0], -1)
        else:
            out = mlp(x)
        return out.transpose(0, 1)

    def forward(self, obs: th.Tensor) -> th.Tensor:
        out = self.preactivation(obs)
        return th.tanh(out) if self.squash else out

    def act(self, obs: th.Tensor) -> th.Tensor:
        """
        :meth:`forward` for acting: equal to it bit for bit, without the per-layer module dispatch that dominates
        its cost at batch 1 (forward hooks on the layers do not run).

        :param obs: ``(batch, n_agents, obs_dim)``
        :return: ``(batch, n_agents, out_dim)``
        """
        out = self.preactivation(obs, unhooked=True)
        return th.tanh(out) if self.squash else out


#: The critic layouts of :class:`MADDPGPolicy`: one critic per agent (MADDPG), or one for the team (PMIC's release).
CRITICS = ("per_agent", "team")


class CentralizedCritic(nn.Module):
    """
    The centralised critics Q_i(o_1..o_N, a_1..a_N): one per agent, or one for the whole team.

    Every critic can be given its own joint action (``forward_per_critic``), which is what the actor
    update needs: critic i sees mu_i(o_i) in slot i and the batch actions elsewhere. A team critic is
    one network Q(o_1..o_N, a_1..a_N) with one output, which ``forward_per_critic`` evaluates on the joint
    action of every agent's update in turn.

    :param n_agents: number of agents
    :param obs_dim: observation size of one agent
    :param action_dim: action size of one agent as fed to the critic (one-hot size for discrete)
    :param net_arch: hidden layer sizes
    :param activation_fn: activation function
    :param share_parameters: one critic network for every agent, with a one-hot agent id input
    :param team: one critic for the team (no agent id input, one output), as in PMIC's release
    """

    optimizer: th.optim.Optimizer

    def __init__(
        self,
        n_agents: int,
        obs_dim: int,
        action_dim: int,
        net_arch: list[int],
        activation_fn: type[nn.Module] = nn.ReLU,
        share_parameters: bool = False,
        team: bool = False,
    ) -> None:
        super().__init__()
        if team and share_parameters:
            raise ValueError(
                "critic='team' is one network already: share_critic_parameters=True applies to per-agent critics only"
            )
        self.n_agents = n_agents
        self.share_parameters = share_parameters
        self.team = team
        in_dim = n_agents * (obs_dim + action_dim) + (n_agents if share_parameters else 0)
        self.mlp = BatchedMLP(1 if share_parameters or team else n_agents, in_dim, 1, net_arch, activation_fn)

    @property
    def n_outputs(self) -> int:
        """Q values per transition: one per agent, or one for a team critic."""
        return 1 if self.team else self.n_agents

    def _q(self, x: th.Tensor) -> th.Tensor:
        """:param x: ``(n_inputs, batch, joint_dim)``, one input per critic; :return: ``(batch, n_inputs)``"""
        if self.team:
            n_inputs = x.shape[0]
            return self.mlp(x.reshape(1, -1, x.shape[-1])).reshape(n_inputs, -1).transpose(0, 1)
        if self.share_parameters:
            x = th.cat([x, _agent_id_features(self.n_agents, x.shape[1:2], x.device)], dim=-1)
            q = self.mlp(x.reshape(1, -1, x.shape[-1])).reshape(self.n_agents, -1)
        else:
            q = self.mlp(x).squeeze(-1)
        return q.transpose(0, 1)

    def forward(self, obs: th.Tensor, actions: th.Tensor) -> th.Tensor:
        """
        :param obs: ``(batch, n_agents, obs_dim)``
        :param actions: ``(batch, n_agents, action_dim)``, the same joint action for every critic
        :return: ``(batch, n_outputs)``, column i is Q_i (the team's Q for a team critic)
        """
        joint = th.cat([obs.flatten(1), actions.flatten(1)], dim=-1)
        return self._q(joint.unsqueeze(0).expand(self.n_outputs, *joint.shape))

    def forward_per_critic(self, obs: th.Tensor, actions: th.Tensor) -> th.Tensor:
        """
        :param obs: ``(batch, n_agents, obs_dim)``
        :param actions: ``(n_agents, batch, n_agents, action_dim)``, entry i is the joint action critic i sees
            (for a team critic: the joint action of agent i's update)
        :return: ``(batch, n_agents)``
        """
        flat_obs = obs.flatten(1).unsqueeze(0).expand(self.n_agents, -1, -1)
        return self._q(th.cat([flat_obs, actions.flatten(2)], dim=-1))


class MADDPGPolicy(BasePolicy):
    """
    Policy of MADDPG: decentralised actors, centralised critics and their target networks.

    :param observation_space: joint observation space ``Box((n_agents, obs_dim))``
    :param action_space: joint action space, ``Box((n_agents, act_dim))`` or ``MultiDiscrete``
    :param lr_schedule: learning rate schedule (the algorithm sets the critic's own rate)
    :param net_arch: hidden layer sizes, a list for both or ``dict(pi=[...], qf=[...])``
    :param activation_fn: activation function
    :param share_actor_parameters: one actor network for all agents (agent id as input)
    :param share_critic_parameters: one critic network for all agents (agent id as input)
    :param critic: ``"per_agent"`` (MADDPG: critic i regresses on agent i's reward) or ``"team"`` (PMIC's
        release, ``algorithms/mpe_new_maxminMADDPG.py``, ``MA_T_DDPG``: one critic on the concatenated
        observations and the joint action, regressing on agent 0's reward)
    :param gumbel_temperature: temperature of the Gumbel-softmax of discrete actors
    :param optimizer_class: optimizer class
    :param optimizer_kwargs: optimizer keyword arguments, excluding the learning rate
    """

    actor: MultiAgentActor
    actor_target: MultiAgentActor
    critic: CentralizedCritic
    critic_target: CentralizedCritic

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        lr_schedule: Schedule,
        net_arch: list[int] | dict[str, list[int]] | None = None,
        activation_fn: type[nn.Module] = nn.ReLU,
        share_actor_parameters: bool = False,
        share_critic_parameters: bool = False,
        critic: str = "per_agent",
        gumbel_temperature: float = 1.0,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
    ) -> None:
        self.spec: JointSpec = joint_spec(observation_space, action_space)
        self._parameters_on_cpu: bool | None = None
        super().__init__(
            observation_space,
            action_space,
            optimizer_class=optimizer_class,
            optimizer_kwargs=optimizer_kwargs,
            squash_output=not self.spec.discrete,
        )
        real(low=0.0, low_open=True)("gumbel_temperature", gumbel_temperature)
        choice(CRITICS)("critic", critic)
        if net_arch is None:
            net_arch = [64, 64]
        if isinstance(net_arch, dict):
            if set(net_arch) != {"pi", "qf"}:
                raise ValueError(f"net_arch as a dict needs exactly the keys 'pi' and 'qf', got {sorted(net_arch)}")
            actor_arch, critic_arch = list(net_arch["pi"]), list(net_arch["qf"])
        else:
            actor_arch = critic_arch = list(net_arch)
        self.net_arch = net_arch
        self.activation_fn = activation_fn
        self.share_actor_parameters = share_actor_parameters
        self.share_critic_parameters = share_critic_parameters
        self.critic_layout = critic
        self.gumbel_temperature = gumbel_temperature
        self._actor_arch, self._critic_arch = actor_arch, critic_arch
        self._build(lr_schedule)

    def make_actor(self) -> MultiAgentActor:
        """
        A new set of actors, one per agent, with this policy's architecture (as TD3Policy.make_actor).

        Called for the actors and for their targets; a subclass overrides it to change the actor network.

        :return: the batched actors, freshly initialised
        """
        spec = self.spec
        return MultiAgentActor(
            spec.n_agents,
            spec.obs_dim,
            spec.action_dim,
            self._actor_arch,
            self.activation_fn,
            share_parameters=self.share_actor_parameters,
            squash=not spec.discrete,
        )

    def make_critic(self) -> CentralizedCritic:
        """
        A new set of centralised critics, one per agent, with this policy's architecture (as TD3Policy.make_critic).

        Called for the critics and for their targets; a subclass overrides it to change the critic network.

        :return: the batched critics, freshly initialised
        """
        spec = self.spec
        return CentralizedCritic(
            spec.n_agents,
            spec.obs_dim,
            spec.action_dim,
            self._critic_arch,
            self.activation_fn,
            share_parameters=self.share_critic_parameters,
            team=self.critic_layout == "team",
        )

    def _build(self, lr_schedule: Schedule) -> None:
        self.actor = self.make_actor()
        self.actor_target = self.make_actor()
        self.actor_target.load_state_dict(self.actor.state_dict())
        self.critic = self.make_critic()
        self.critic_target = self.make_critic()
        self.critic_target.load_state_dict(self.critic.state_dict())
        self.actor.optimizer = self.optimizer_class(self.actor.parameters(), lr=lr_schedule(1), **self.optimizer_kwargs)  # type: ignore[call-arg]
        self.critic.optimizer = self.optimizer_class(self.critic.parameters(), lr=lr_schedule(1), **self.optimizer_kwargs)  # type: ignore[call-arg]
        self.actor_target.train(False)
        self.critic_target.train(False)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(
            dict(
                net_arch=self.net_arch,
                activation_fn=self.activation_fn,
                share_actor_parameters=self.share_actor_parameters,
                share_critic_parameters=self.share_critic_parameters,
                critic=self.critic_layout,
                gumbel_temperature=self.gumbel_temperature,
                lr_schedule=self._dummy_schedule,
                optimizer_class=self.optimizer_class,
                optimizer_kwargs=self.optimizer_kwargs,
            )
        )
        return data

    # --- rewards and actions as the critic sees them -------------------------------------------------

    def critic_rewards(self, rewards: th.Tensor, bonus: th.Tensor | None = None) -> th.Tensor:
        """
        The rewards the critics regress on.

        :param rewards: ``(batch, n_agents)`` extrinsic rewards of the agents
        :param bonus: ``(batch, n_agents)`` intrinsic bonus of each agent, or ``None``
        :return: ``(batch, n_agents)`` ``r_i + b_i`` for per-agent critics; ``(batch, 1)`` for a team critic:
            agent 0's reward, which the release trains on (``reward = reward[0]`` in ``run_maxminMADDPG.py``;
            every predator of Predator-Prey gets the same one), plus the agents' mean bonus, so that a
            per-agent bonus (SCIC's) counts every agent's and a shared one (PMIC's) counts once
        """
        if self.critic_layout == "team":
            team = rewards[:, :1]
            return team if bonus is None else team + bonus.mean(dim=1, keepdim=True)
        return rewards if bonus is None else rewards + bonus

    def critic_actions(self, buffer_actions: th.Tensor) -> th.Tensor:
        """
        Stored actions in the critic's input format.

        :param buffer_actions: ``(batch, n_agents, act_dim)`` in [-1, 1], or ``(batch, n_agents)`` indices
        :return: ``(batch, n_agents, action_dim)`` (one-hot for discrete actions)
        """
        if self.spec.discrete:
            return F.one_hot(buffer_actions.long(), self.spec.action_dim).float()
        return buffer_actions

    def policy_actions(self, obs: th.Tensor, target: bool = False) -> tuple[th.Tensor, th.Tensor]:
        """
        Differentiable actions of the actors for the critics.

        Box actions are the tanh outputs. Discrete actions are straight-through Gumbel-softmax samples:
        one-hot in the forward pass, the gradient of the relaxed sample in the backward pass.

        :param obs: ``(batch, n_agents, obs_dim)``
        :param target: use the target actors
        :return: the actions ``(batch, n_agents, action_dim)`` and the pre-activations (for regularisation)
        """
        actor = self.actor_target if target else self.actor
        pre = actor.preactivation(obs)
        if self.spec.discrete:
            return F.gumbel_softmax(pre, tau=self.gumbel_temperature, hard=True), pre
        return th.tanh(pre), pre

    def forward(self, observation: PyTorchObs, deterministic: bool = False) -> th.Tensor:
        return self._predict(observation, deterministic=deterministic)

    def _predict(self, observation: PyTorchObs, deterministic: bool = False) -> th.Tensor:
        assert isinstance(observation, th.Tensor)
        # predict() turns float64 arrays and lists into float64 tensors; the networks are float32.
        observation = observation.float()
        if not self.spec.discrete:
            # Exploration noise for Box actions is added by the algorithm (``action_noise``).
            return self.actor(observation)
        logits = self.actor(observation)
        if deterministic:
            return logits.argmax(dim=-1)
        # Sampling from the softmax is what the Gumbel-max trick behind Gumbel-softmax draws from.
        return th.distributions.Categorical(logits=logits / self.gumbel_temperature).sample()

    def predict(
        self,
        observation: np.ndarray | dict[str, np.ndarray],
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """
        SB3's ``BasePolicy.predict``, with a short path for the case of every env step.

        For a float32 joint observation ``(n_agents, obs_dim)`` or a batch of them, a policy on the CPU and Box
        actions, SB3's generic checks (``obs_to_tensor``, the device lookup over all parameters) cost more than
        the actors themselves at batch 1, and so does ``nn.Module``'s dispatch of every layer. The short path makes
        the same tensor, the same layer operations (:meth:`MultiAgentActor.act`) and the same rescaling, so its
        actions equal SB3's bit for bit; every other input goes through SB3's.
        """
        if (
            self.spec.discrete
            or not isinstance(observation, np.ndarray)
            or observation.dtype != np.float32
            or observation.shape[-2:] != self.observation_space.shape
            or observation.ndim not in (2, 3)
            or not self._on_cpu()
        ):
            return super().predict(observation, state, episode_start, deterministic)
        self.set_training_mode(False)
        batch = observation if observation.ndim == 3 else observation[None]
        with th.no_grad():
            tensor = th.as_tensor(batch)
            # A subclass's own actor network or _predict keeps its call; this class's actor acts unhooked.
            if type(self.actor) is MultiAgentActor and type(self)._predict is MADDPGPolicy._predict:
                actions = self.actor.act(tensor).numpy()
            else:
                actions = self._predict(tensor, deterministic=deterministic).numpy()
        actions = self.unscale_action(actions)
        return (actions if observation.ndim == 3 else actions[0]), state

    def _on_cpu(self) -> bool:
        # SB3's ``device`` walks every parameter; the answer only changes through ``to()``/``cuda()``, i.e. _apply.
        if self._parameters_on_cpu is None:
            self._parameters_on_cpu = self.device.type == "cpu"
        return self._parameters_on_cpu

    def _apply(self, fn: Any, recurse: bool = True) -> MADDPGPolicy:
        self._parameters_on_cpu = None
        return super()._apply(fn, recurse)

    def set_training_mode(self, mode: bool) -> None:
        # SB3 calls this before every predict(), i.e. at every env step; walking the modules each time costs
        # about 0.2 ms per step, a tenth of a PMIC-protocol step. The networks have no dropout or batch norm,
        # so the mode never changes an output; it is still kept as SB3 expects.
        if self.training == mode and self.actor.training == mode and self.critic.training == mode:
            return
        self.actor.train(mode)
        self.critic.train(mode)
        self.training = mode


MlpPolicy = MADDPGPolicy
