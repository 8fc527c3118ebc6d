"""MADDPG (Lowe et al. 2017; the paper's §3.2): decentralised actors, centralised critics.

Each UAV's actor maps its own observation to its action; each UAV's critic scores the joint
observation and the joint action (eqs. 10-11). All agents' actors, and all critics, are one
batched network each (see swarmdeck.algos.common). Shapes: B envs, N UAVs, D obs, b batch.
CMD-MADDPG (cmd_maddpg.py) extends this class in three marked places: the actor, the critic's
extra input, and what the replay stores.
"""

import contextlib
import copy
from typing import Any

import torch
from torch import Tensor, nn

from swarmdeck.algos import planner_imitation, shield_imitation
from swarmdeck.algos.augment import SymmetryAugment
from swarmdeck.algos.common import (
    BatchedMLP,
    NStepWindow,
    adam,
    clip_grad_per_agent,
    soft_update,
)
from swarmdeck.algos.configs import MaddpgConfig, check_pairing
from swarmdeck.algos.own_action import q_with_own_action
from swarmdeck.algos.replay import ReplayBuffer
from swarmdeck.env.config import EnvConfig
from swarmdeck.env.core import StepOutput
from swarmdeck.env.dynamics import obs_dim, weighted_reward


def zone_terms(terms: dict[str, Tensor]) -> Tensor:
    """(B, N) each UAV's unweighted threat-collision plus early-warning terms: what the zone
    curriculum scales and what ``zone_replay_share`` flags (the early-warning term counts
    teammates' rings too)."""
    return terms["threat_collision"] + terms["early_warning"]


class MADDPG:
    """The learner: acts in batched envs, stores transitions, updates all agents at once."""

    config: MaddpgConfig

    def __init__(self, config: MaddpgConfig, env_config: EnvConfig, seed: int = 0) -> None:
        check_pairing(config, env_config)
        self.config = config
        self.env_config = env_config
        self.device = torch.device(config.device)
        self.n_agents = env_config.n_uavs
        self.obs_dim = obs_dim(env_config)
        self.generator = torch.Generator(device=self.device).manual_seed(seed)
        torch.manual_seed(seed)  # network initialisation
        N, D = self.n_agents, self.obs_dim
        self.actor = self.build_actor().to(self.device)
        critic_in = N * D + N * 2 + self.critic_extra_dim()
        # Twin critics: agent i's two are rows i and N + i of one stack.
        self.n_critics = 2 * N if config.twin_critics else N
        self.critic = self.build_critic(self.n_critics, critic_in)
        self.target_actor = copy.deepcopy(self.actor)
        self.target_critic = copy.deepcopy(self.critic)
        self.actor_opt = adam(self.actor, config.actor_lr)
        self.critic_opt = adam(self.critic, config.critic_lr)
        # ``zone_critic``: each UAV's zone penalties get a critic of their own, same input.
        self.zone_q: BatchedMLP | None = None
        if config.zone_critic:
            self.zone_q = self.build_critic(N, critic_in)
            self.target_zone_q = copy.deepcopy(self.zone_q)
            self.zone_q_opt = adam(self.zone_q, config.critic_lr)
        specs = self.replay_specs(config, env_config)
        self.buffer = ReplayBuffer(
            config.buffer_size,
            specs,
            self.device,
            flagged_share=config.zone_replay_share,
            priority_exponent=config.priority_replay,
            successors=self.successors(config),
        )
        self.window = NStepWindow(config.n_step, config.gamma) if config.n_step > 1 else None
        """Holds the last n - 1 steps until their n-step transitions are complete."""
        self.augment = SymmetryAugment(env_config, self.device) if config.symmetry_augment else None
        self.updates = 0
        self.last_actor_loss = 0.0
        """The actor loss of the latest actor step (``policy_delay`` skips some updates')."""
        self.last_teacher_kept = 1.0
        """``planner_imitation``: the share of its pairs the Q-filter kept, at that step."""
        self.zone_penalty_scale = 1.0
        """The share of the zone penalties the updates train on (``zone_penalty_ramp``); the
        training loop sets it from its progress."""
        self.priority_beta = config.priority_beta
        """Prioritized replay's importance exponent now; the training loop raises it."""

    def build_critic(self, count: int, critic_in: int) -> BatchedMLP:
        """``count`` critics on the joint input (b, In), one MLP each; or, ``shared_critic``,
        one MLP for all, whose first layer's bias is each critic's own and which also reads
        its UAV's own observation and action (``own_input``) through a weight of its own:
        the joint input's product with the first layer is then computed once for every UAV."""
        H, shared = self.config.hidden, self.config.shared_critic
        own_in = self.obs_dim + 2 if shared else 0
        mlp = BatchedMLP(
            count, [critic_in, H, H, 1], shared=shared, own_first_bias=shared, own_in=own_in
        )
        return mlp.to(self.device)

    def own_input(self, obs: Tensor, actions: Tensor) -> Tensor | None:
        """(N, b, D + 2) each UAV's own observation and action, from (b, N, D) and (b, N, 2),
        for a shared critic; None for separate critics (each has its UAV's columns)."""
        if not self.config.shared_critic:
            return None
        return torch.cat((obs, actions), -1).transpose(0, 1)

    def critics_total(self, losses: Tensor) -> Tensor:
        """The critics' losses (K,) as one: their sum, each critic its own gradient; one
        shared critic's, their mean (as ``shared_actor``'s actor loss)."""
        return losses.mean() if self.config.shared_critic else losses.sum()

    # ----------------------------------------------------------- ALGO LOGIC: the actor
    def build_actor(self) -> nn.Module:
        """One MLP per UAV (or one for all, ``shared_actor``): own observation -> pre-tanh
        action."""
        H = self.config.hidden
        return BatchedMLP(self.n_agents, [self.obs_dim, H, H, 2], self.config.shared_actor)

    def actor_logits(self, actor: nn.Module, batch: dict[str, Tensor], nxt: bool) -> Tensor:
        """(N, b, 2) pre-tanh actions of every agent for the stored obs at t (or t+1)."""
        obs = batch["next_obs" if nxt else "obs"]
        out: Tensor = actor(obs.transpose(0, 1))
        return out

    # ------------------------------------------------- ALGO LOGIC: the critic's input
    def critic_extra_dim(self) -> int:
        """Size of what the critic sees besides the joint observation and action."""
        return 0

    def critic_extra(self, batch: dict[str, Tensor], nxt: bool) -> Tensor | None:
        """(b, extra) extra critic input at t (or t+1), or None."""
        return None

    # ------------------------------------------------------ ALGO LOGIC: what is stored
    @classmethod
    def replay_specs(
        cls, config: MaddpgConfig, env_config: EnvConfig
    ) -> dict[str, tuple[int, ...]]:
        """The shape of one transition's value for every replay field (float32 each)."""
        N, D = env_config.n_uavs, obs_dim(env_config)
        return {
            "obs": (N, D),
            "action": (N, 2),
            "reward": (N,),
            "next_obs": (N, D),
            "terminated": (),
            # The zone penalties' share of the reward, kept apart for the curriculum.
            **({"zone_reward": (N,)} if cls.keeps_zone_reward(config) else {}),
            # planner_imitation: the classical planner's move, beside the move flown.
            **({"teacher_action": (N, 2)} if config.planner_imitation > 0 else {}),
            # n-step transitions: gamma ** (steps summed), the factor of the bootstrap.
            **({"discount": ()} if config.n_step > 1 else {}),
        }

    @staticmethod
    def keeps_zone_reward(config: MaddpgConfig) -> bool:
        """Whether the replay keeps each transition's zone penalties apart from its reward."""
        return config.zone_penalty_ramp > 0 or config.zone_critic

    @classmethod
    def successors(cls, config: MaddpgConfig) -> tuple[tuple[str, str], ...]:
        """The (field, next field) pairs whose next field the replay reads from the next
        transition's field (``SuccessorStore``): ``next_obs`` is the next transition's ``obs``,
        so each observation is kept once, where transitions are one step long (an n-step one
        ends n steps on)."""
        return (("obs", "next_obs"),) if config.n_step == 1 else ()

    @classmethod
    def replay_bytes(cls, config: MaddpgConfig, env_config: EnvConfig) -> int:
        """The replay's memory at ``config.buffer_size`` transitions, allocated up front."""
        return ReplayBuffer.allocated_bytes(
            config.buffer_size,
            cls.replay_specs(config, env_config),
            flagged=config.zone_replay_share > 0,
            prioritized=config.priority_replay > 0,
            successors=cls.successors(config),
        )

    # ----------------------------------------------------------------------- acting
    def begin(self, n_envs: int) -> None:
        """Prepare the per-environment acting state of ``n_envs`` environments."""

    def acting_state(self) -> dict[str, Tensor]:
        """The per-environment acting state (none for MADDPG), for checkpoints."""
        return {}

    def load_acting_state(self, state: dict[str, Tensor]) -> None:
        """Restore what ``acting_state`` returned."""

    @torch.no_grad()
    def act(self, obs: Tensor, noise_std: float = 0.0) -> Tensor:
        """(B, N, 2) actions for observations (B, N, D); Gaussian noise when exploring."""
        logits: Tensor = self.actor(obs.transpose(0, 1))
        return self._explore(torch.tanh(logits).transpose(0, 1), noise_std)

    def _explore(self, actions: Tensor, noise_std: float) -> Tensor:
        if noise_std > 0:
            noise = torch.randn(actions.shape, generator=self.generator, device=self.device)
            actions = (actions + noise_std * noise).clamp(-1.0, 1.0)
        return actions

    def after_step(self, out: StepOutput) -> None:
        """Keep the acting state current when acting without storing (evaluation)."""

    def store(
        self, obs: Tensor, actions: Tensor, out: StepOutput, taught: Tensor | None = None
    ) -> None:
        """Add the batch of transitions that ``out`` ended to the replay (and keep the acting
        state current, as ``after_step`` does); ``taught`` (B, N, 2): the planner's moves
        for ``obs``, which ``planner_imitation`` needs."""
        flags = None
        if self.config.zone_replay_share > 0:  # some UAV paid a zone term (both are <= 0)
            flags = (zone_terms(out.reward_terms) != 0).any(1)
        batch = self.transition(obs, actions, out)
        if self.config.planner_imitation > 0:
            if taught is None:
                raise ValueError("planner_imitation: store() needs the planner's moves (taught)")
            batch["teacher_action"] = taught
        if self.window is not None:
            ready = self.window.push(batch, out.done, flags)
            if ready is None:
                return
            batch, flags = ready
        self.buffer.add(batch, flags)

    def transition(self, obs: Tensor, actions: Tensor, out: StepOutput) -> dict[str, Tensor]:
        """One step's transitions as replay fields, each (B, ...)."""
        batch = {
            "obs": obs,
            "action": actions,
            "reward": out.reward,
            "next_obs": out.next_obs,
            "terminated": out.terminated.to(torch.float32),
        }
        if self.keeps_zone_reward(self.config):
            batch["zone_reward"] = self.zone_reward(out.reward_terms)
        return batch

    def zone_reward(self, terms: dict[str, Tensor]) -> Tensor:
        """(B, N) the part of each UAV's reward that the threat-collision and early-warning
        terms make, weighted local and global as the environment weights the whole reward."""
        return weighted_reward(zone_terms(terms), self.env_config, agent_dim=1)

    def training_reward(self, batch: dict[str, Tensor]) -> Tensor:
        """(b, N) the rewards the updates learn from: the stored ones, with the zone penalties
        at ``zone_penalty_scale`` of their size while the curriculum ramps them up. Computed
        when sampled, so every stored transition is read at the current scale. With
        ``zone_critic``, the reward without the zone penalties, which the zone critic learns
        (the scale then applies where the actor adds the two critics up)."""
        reward = batch["reward"]
        if self.zone_q is not None:
            return reward - batch["zone_reward"]
        if "zone_reward" in batch and self.zone_penalty_scale < 1.0:
            reward = reward - (1.0 - self.zone_penalty_scale) * batch["zone_reward"]
        return reward

    # --------------------------------------------------------------------- learning
    def update(self) -> dict[str, float]:
        """One gradient step of every critic (eq. 11) and, every ``policy_delay`` updates,
        of every actor (eq. 10) and the target networks."""
        c = self.config
        N, K = self.n_agents, self.n_critics
        weight: Tensor | None = None
        if self.buffer.priorities is not None:
            batch, rows, weight = self.buffer.sample_prioritized(
                c.batch_size, self.generator, self.priority_beta
            )
        else:
            batch = self.buffer.sample(c.batch_size, self.generator)
        if self.augment is not None:
            batch = self.augment(batch, self.generator)
        b = c.batch_size
        next_joint = batch["next_obs"].reshape(b, -1)

        with torch.no_grad(), self.lowered():
            next_actions = torch.tanh(self.actor_logits(self.target_actor, batch, nxt=True))
            if c.target_noise > 0:  # target policy smoothing
                noise = torch.randn(
                    next_actions.shape, generator=self.generator, device=self.device
                )
                smoothing = (c.target_noise * noise).clamp(
                    -c.target_noise_clip, c.target_noise_clip
                )
                next_actions = (next_actions + smoothing).clamp(-1.0, 1.0)
            next_in = self._critic_input(
                next_joint,
                next_actions.transpose(0, 1).reshape(b, -1),
                self.critic_extra(batch, nxt=True),
            )
            next_own = self.own_input(batch["next_obs"], next_actions.transpose(0, 1))
            next_q = self.target_critic(next_in, next_own)[..., 0]  # (K, b)
            if K > N:  # clipped double Q: the smaller of each agent's two
                next_q = torch.minimum(next_q[:N], next_q[N:])
            alive = 1.0 - batch["terminated"]
            discount = batch.get("discount", c.gamma)
            y = self.training_reward(batch).T + discount * alive * next_q  # (N, b)

        stored_in, stored_own = self.stored_inputs(batch)
        with self.lowered():
            q = self.critic(stored_in, stored_own)[..., 0]  # (K, b)
        # (K, b) as (critics per agent, N, b): each agent's critics against its one target.
        td = q.view(-1, N, b) - y
        squared = td.square() if weight is None else weight * td.square()  # PER: weighted
        critic_loss = self.critics_total(squared.mean(-1).reshape(-1))
        self.critic_opt.zero_grad(set_to_none=True)
        critic_loss.backward()  # type: ignore[no-untyped-call]  # (torch leaves it untyped)
        clip_grad_per_agent(self.critic, c.grad_clip)
        self.critic_opt.step()

        zone_td = self._zone_critic_step(
            batch, (next_in, next_own), (stored_in, stored_own), weight
        )
        if weight is not None:  # prioritized: the batch's priorities refreshed
            largest = td.detach().abs().amax((0, 1))
            if zone_td is not None:
                largest = torch.maximum(largest, zone_td.abs().amax(0))
            self.buffer.update_priorities(rows, largest)

        self.updates += 1
        if self.updates % c.policy_delay == 0:
            self.last_actor_loss = self._actor_step(batch, stored_in, stored_own)
            soft_update(self.target_actor, self.actor, c.tau)
            soft_update(self.target_critic, self.critic, c.tau)
            if self.zone_q is not None:
                soft_update(self.target_zone_q, self.zone_q, c.tau)
        for _ in range(c.planner_imitation_steps):
            self._lesson_step()
        return {
            "critic_loss": squared.detach().mean(-1).sum().item() / K,  # per critic
            "actor_loss": self.last_actor_loss,
            "q_mean": q.detach()[:N].mean().item(),
            **({"teacher_kept": self.last_teacher_kept} if c.planner_imitation > 0 else {}),
        }

    def lowered(self) -> contextlib.AbstractContextManager[None]:
        """The context of the update's forward passes: an autocast to ``update_dtype`` where
        that is bfloat16 (the output layers leave it, ``BatchedLinear.full_precision``), or
        nothing. The backward passes run outside it, in the dtypes the forward chose."""
        if self.config.update_dtype == "float32":
            return contextlib.nullcontext()
        return torch.autocast(self.device.type, dtype=getattr(torch, self.config.update_dtype))

    def _zone_critic_step(
        self,
        batch: dict[str, Tensor],
        next_in: tuple[Tensor, Tensor | None],
        stored_in: tuple[Tensor, Tensor | None],
        weight: Tensor | None,
    ) -> Tensor | None:
        """One gradient step of the zone critics (``zone_critic``) toward the zone penalties
        plus their discounted value one step on; returns their errors (N, b), or None. The
        inputs are (joint input, own input) pairs, at t + 1 and t."""
        if self.zone_q is None:
            return None
        c = self.config
        with torch.no_grad(), self.lowered():
            next_q = self.target_zone_q(*next_in)[..., 0]
            alive = 1.0 - batch["terminated"]
            y = batch["zone_reward"].T + batch.get("discount", c.gamma) * alive * next_q
        with self.lowered():
            td: Tensor = self.zone_q(*stored_in)[..., 0] - y
        squared = td.square() if weight is None else weight * td.square()
        loss = self.critics_total(squared.mean(-1))
        self.zone_q_opt.zero_grad(set_to_none=True)
        loss.backward()  # type: ignore[no-untyped-call]  # (torch leaves it untyped)
        clip_grad_per_agent(self.zone_q, c.grad_clip)
        self.zone_q_opt.step()
        return td.detach()

    def _actor_step(
        self, batch: dict[str, Tensor], stored_in: Tensor, stored_own: Tensor | None
    ) -> float:
        """One gradient step of every actor; returns the mean of the agents' losses."""
        c = self.config
        with self.lowered():
            # Each agent's critic sees its own fresh action and the others' stored actions.
            logits = self.actor_logits(self.actor, batch, nxt=False)  # (N, b, 2)
            fresh = torch.tanh(logits)
            actor_q = self.own_action_value(batch, stored_in, fresh, stored_own)
        near = planner_imitation.near_where(c, self.env_config, batch["obs"])
        share = planner_imitation.critic_share(c, near)
        valued = actor_q if share is None else actor_q * share
        per_agent = -valued.mean(1) + c.action_reg * logits.square().mean((1, 2))  # (N,)
        if c.planner_imitation > 0:

            def value(own: Tensor) -> Tensor:  # every UAV's critic, its own action ``own``
                return self.own_action_value(batch, stored_in, own, stored_own)

            with torch.no_grad(), self.lowered():
                keep = planner_imitation.taught_where(c, batch, value, actor_q.detach(), near)
            self.last_teacher_kept = planner_imitation.kept_share(keep)
            lesson = planner_imitation.lesson_weight(c, keep, near)
            per_agent = per_agent + c.planner_imitation * planner_imitation.planner_gap(
                fresh, batch["teacher_action"], lesson
            )
        if c.shield_imitation > 0:
            weight = c.shield_imitation
            if c.shield_imitation_ramp:
                weight *= self.zone_penalty_scale
            per_agent = per_agent + weight * shield_imitation.shield_excess(
                self.env_config, c.shield_imitation_of, fresh, batch
            )
        self._descend_actors(per_agent)
        return per_agent.mean().item()

    def _descend_actors(self, per_agent: Tensor) -> None:
        """One clipped Adam step of the actors on their losses ``per_agent`` (N,): separate
        actors each on its own loss, one shared actor on the agents' mean gradient."""
        c = self.config
        actor_loss = per_agent.mean() if c.shared_actor else per_agent.sum()
        self.actor_opt.zero_grad(set_to_none=True)
        actor_loss.backward()  # type: ignore[no-untyped-call]  # (torch leaves it untyped)
        clip_grad_per_agent(self.actor, c.grad_clip)
        self.actor_opt.step()

    def _lesson_step(self) -> None:
        """One gradient step of every actor on ``planner_imitation``'s lesson alone, on a
        fresh batch from the replay, drawn by ``sample`` (uniform, with zone_replay_share's
        flagged share, never by priority; ``planner_imitation_steps``)."""
        c = self.config
        batch = self.buffer.sample(c.batch_size, self.generator)
        if self.augment is not None:
            batch = self.augment(batch, self.generator)
        with self.lowered():
            fresh = torch.tanh(self.actor_logits(self.actor, batch, nxt=False))  # (N, b, 2)
        gap = planner_imitation.planner_gap(fresh, batch["teacher_action"], None)
        self._descend_actors(c.planner_imitation * gap)

    def own_action_value(
        self,
        batch: dict[str, Tensor],
        stored_in: Tensor,
        actions: Tensor,
        stored_own: Tensor | None = None,
    ) -> Tensor:
        """(N, b) what the actor follows: each critic on the stored joint input with its own
        agent's action replaced (``actions`` (N, b, 2)), plus, with ``zone_critic``, the
        zones' value at the curriculum's current share."""
        stored, D = batch["action"], self.obs_dim
        q = q_with_own_action(self.critic, stored_in, actions, stored, D, stored_own)
        if self.zone_q is not None:
            zone_q = q_with_own_action(self.zone_q, stored_in, actions, stored, D, stored_own)
            q = q + self.zone_penalty_scale * zone_q
        return q

    @torch.no_grad()
    def critic_q(self, batch: dict[str, Tensor]) -> Tensor:
        """(N, b) each agent's critic (the first of its two with ``twin_critics``) on the
        stored observations and actions of ``batch``, replay fields as ``transition`` makes."""
        joint, own = self.stored_inputs(batch)
        q: Tensor = self.critic(joint, own)[: self.n_agents, :, 0]
        if self.zone_q is not None:  # the whole reward's value: the two critics' sum
            q = q + self.zone_q(joint, own)[..., 0]
        return q

    def stored_inputs(self, batch: dict[str, Tensor]) -> tuple[Tensor, Tensor | None]:
        """The critics' joint input (b, ...) and own input (``own_input``) on the stored
        observations and actions of ``batch``."""
        b = batch["obs"].shape[0]
        joint = self._critic_input(
            batch["obs"].reshape(b, -1),
            batch["action"].reshape(b, -1),
            self.critic_extra(batch, nxt=False),
        )
        return joint, self.own_input(batch["obs"], batch["action"])

    @staticmethod
    def _critic_input(obs: Tensor, actions: Tensor, extra: Tensor | None) -> Tensor:
        parts = [obs, actions] if extra is None else [obs, actions, extra]
        return torch.cat(parts, -1)

    # ------------------------------------------------------------------ checkpoints
    def state_dict(self, with_replay: bool = True) -> dict[str, Any]:
        """Everything needed to act (and, with the replay, to resume training exactly)."""
        state: dict[str, Any] = {
            "actor": self.actor.state_dict(),
            "critic": self.critic.state_dict(),
            "target_actor": self.target_actor.state_dict(),
            "target_critic": self.target_critic.state_dict(),
            "actor_opt": self.actor_opt.state_dict(),
            "critic_opt": self.critic_opt.state_dict(),
            "generator": self.generator.get_state(),
            "updates": self.updates,
            "last_actor_loss": self.last_actor_loss,
        }
        if self.zone_q is not None:
            state["zone_q"] = self.zone_q.state_dict()
            state["target_zone_q"] = self.target_zone_q.state_dict()
            state["zone_q_opt"] = self.zone_q_opt.state_dict()
        if with_replay:
            state["replay"] = self.buffer.state_dict()
            if self.window is not None:
                state["n_step_window"] = self.window.state_dict()
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore what ``state_dict`` saved."""
        self.actor.load_state_dict(state["actor"])
        self.critic.load_state_dict(state["critic"])
        self.target_actor.load_state_dict(state["target_actor"])
        self.target_critic.load_state_dict(state["target_critic"])
        self.actor_opt.load_state_dict(state["actor_opt"])
        self.critic_opt.load_state_dict(state["critic_opt"])
        self.generator.set_state(state["generator"])
        self.updates = int(state["updates"])
        self.last_actor_loss = float(state.get("last_actor_loss", 0.0))
        if self.zone_q is not None:
            self.zone_q.load_state_dict(state["zone_q"])
            self.target_zone_q.load_state_dict(state["target_zone_q"])
            self.zone_q_opt.load_state_dict(state["zone_q_opt"])
        if "replay" in state:
            self.buffer.load_state_dict(state["replay"])
        if self.window is not None and "n_step_window" in state:
            self.window.load_state_dict(state["n_step_window"])
