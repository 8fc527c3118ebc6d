"""CMD-MADDPG (the paper's §3.3): MADDPG with a complex memory driver and a δ-weighted critic.

(a) The complex memory driver, in the line of MD-MADDPG (Pesce & Montana 2020): the team
shares a memory vector. Every step the UAVs take turns, in index order: UAV i encodes its
observation, reads the memory through a read gate, writes a gated update, and acts on
(encoding, what it read, the memory it wrote). The replay stores the memory each actor saw
before its read, at t and at t+1, so that the update replays exactly what acting saw.
(b) The critic of eqs. (12)-(13): the enemy targets' actions enter weighted by δ, the team's
estimated probability of each target strategy, here the 8 headings, filtered from the fuzzy
position history (``HeadingEstimator``).
(c) The reward: the global reward plus the partial local terms (``reward_mode``).
"""

import torch
from torch import Tensor, nn

from swarmdeck.algos.common import BatchedLinear
from swarmdeck.algos.configs import CmdMaddpgConfig, MaddpgConfig
from swarmdeck.algos.maddpg import MADDPG
from swarmdeck.env.config import EnvConfig
from swarmdeck.env.core import StepOutput
from swarmdeck.env.dynamics import HEADINGS, obs_layout

N_STRATEGIES = len(HEADINGS)


def delta_dim(n_targets: int) -> int:
    """Size of the critic's δ input: per target, δ over the strategies and the expected
    heading vector (``HeadingEstimator.features``)."""
    return n_targets * (N_STRATEGIES + 2)


class MemoryActor(nn.Module):
    """Every UAV's memory-driven actor, weights stacked per UAV (A = n_uavs).

    encode e = relu(W_e o); h = [e, m]; read r = sigmoid(W_r h) * m;
    write m' = g * tanh(W_c h) + (1 - g) * m with g = sigmoid(W_g h);
    action = W_2 relu(W_1 [e, r, m']) (pre-tanh). ``shared``: one set of these weights that
    every UAV uses, each still in its turn.
    """

    def __init__(
        self, n_agents: int, obs_dim: int, memory: int, hidden: int, shared: bool = False
    ) -> None:
        super().__init__()
        A, S = n_agents, shared
        self.encode = BatchedLinear(A, obs_dim, hidden, S)
        self.read_gate = BatchedLinear(A, hidden + memory, memory, S)
        self.write_gate = BatchedLinear(A, hidden + memory, memory, S)
        self.content = BatchedLinear(A, hidden + memory, memory, S)
        self.policy = BatchedLinear(A, hidden + 2 * memory, hidden, S)
        self.head = BatchedLinear(A, hidden, 2, S, full_precision=True)

    def forward(self, obs: Tensor, memory: Tensor) -> tuple[Tensor, Tensor]:
        """All agents at once, each with the memory it saw: (A, b, D), (A, b, H) ->
        (pre-tanh actions (A, b, 2), written memories (A, b, H))."""
        e = torch.relu(self.encode(obs))
        h = torch.cat((e, memory), -1)
        read = torch.sigmoid(self.read_gate(h)) * memory
        gate = torch.sigmoid(self.write_gate(h))
        written = gate * torch.tanh(self.content(h)) + (1 - gate) * memory
        x = torch.relu(self.policy(torch.cat((e, read, written), -1)))
        return self.head(x), written

    def agent(self, i: int, obs: Tensor, memory: Tensor) -> tuple[Tensor, Tensor]:
        """UAV i alone: (b, D), (b, H) -> (pre-tanh action (b, 2), written memory (b, H))."""
        e = torch.relu(self.encode.agent(i, obs))
        h = torch.cat((e, memory), -1)
        read = torch.sigmoid(self.read_gate.agent(i, h)) * memory
        gate = torch.sigmoid(self.write_gate.agent(i, h))
        written = gate * torch.tanh(self.content.agent(i, h)) + (1 - gate) * memory
        x = torch.relu(self.policy.agent(i, torch.cat((e, read, written), -1)))
        return self.head.agent(i, x), written

    def in_turn(self, obs: Tensor, memory: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """The fixed-order pass of one step: UAV 0 reads and writes, then UAV 1 sees that...

        obs (B, N, D), memory (B, H) at the start of the step -> pre-tanh actions (B, N, 2),
        the memory each UAV saw before its read (B, N, H), and the memory after the last
        write (B, H)."""
        actions, seen = [], []
        for i in range(obs.shape[1]):
            seen.append(memory)
            logits, memory = self.agent(i, obs[:, i], memory)
            actions.append(logits)
        return torch.stack(actions, 1), torch.stack(seen, 1), memory


class HeadingEstimator:
    """δ: the team's estimated probability of each target's heading (the 8 strategies),
    from the history of fuzzy positions alone.

    An alpha-beta tracking filter smooths each target's fuzzy positions into a velocity
    estimate v; δ_s is proportional to the Gaussian likelihood of v given heading s at the
    estimator's prior speed: exp(-|v - speed u_s|^2 / (2 sigma^2)), where sigma^2 is the
    filter's steady-state velocity variance under the declared observation noise plus a
    model-mismatch term (targets change speed and heading). The targets' true motion model
    is never used. A captured target's δ no longer changes (its fuzzy offset reads zero).
    """

    def __init__(
        self, env_config: EnvConfig, alpha: float, beta: float, speed: float, device: torch.device
    ) -> None:
        layout = obs_layout(env_config)
        self.own = layout["own_pos"]
        self.offsets = layout["target_offsets"]
        self.alive = layout["target_alive"]
        self.scale = env_config.arena_half_size
        self.n_targets = env_config.n_targets
        self.alpha, self.beta, self.speed = alpha, beta, speed
        noise = env_config.target_position_noise
        steady = noise**2 * 2 * beta**2 / (alpha * (4 - 2 * alpha - beta))
        self.variance = steady + (0.3 * speed) ** 2
        self.directions = torch.tensor(HEADINGS, device=device)  # (8, 2)
        self.position = torch.zeros(0)
        self.velocity = torch.zeros(0)
        self.steps = torch.zeros(0)

    def positions(self, obs: Tensor) -> Tensor:
        """(B, M, 2) the fuzzy target positions, read from UAV 0's observation."""
        view = obs[:, 0]
        offsets = view[:, self.offsets].reshape(-1, 2, self.n_targets).transpose(1, 2)
        return (view[:, self.own][:, None, :] + offsets) * self.scale

    def reset(self, obs: Tensor, mask: Tensor | None = None) -> None:
        """Forget the history where ``mask`` (B,) is true (everywhere if None)."""
        position = self.positions(obs)
        if mask is None or self.position.shape[0] != obs.shape[0]:
            self.position = position
            self.velocity = torch.zeros_like(position)
            self.steps = torch.zeros(obs.shape[0], device=obs.device)
            return
        m = mask[:, None, None]
        self.position = torch.where(m, position, self.position)
        self.velocity = torch.where(m, torch.zeros_like(self.velocity), self.velocity)
        self.steps = torch.where(mask, torch.zeros_like(self.steps), self.steps)

    def update(self, obs: Tensor) -> Tensor:
        """Fold in the observation (B, N, D) of the next step; returns δ (B, M, 8)."""
        alive = obs[:, 0, self.alive] > 0.5  # (B, M)
        predicted = self.position + self.velocity
        residual = self.positions(obs) - predicted
        keep = alive[..., None]
        self.position = torch.where(keep, predicted + self.alpha * residual, self.position)
        self.velocity = torch.where(keep, self.velocity + self.beta * residual, self.velocity)
        self.steps = self.steps + 1
        return self.delta

    @property
    def delta(self) -> Tensor:
        """(B, M, 8) the current estimate (uniform before any motion was seen)."""
        expected = self.speed * self.directions  # (8, 2)
        distance = (self.velocity[:, :, None] - expected).square().sum(-1)
        seen = (self.steps > 0).to(distance.dtype)[:, None, None]
        return torch.softmax(-seen * distance / (2 * self.variance), -1)

    def features(self, delta: Tensor) -> Tensor:
        """(B, M * 10) the critic's δ input: δ over the 8 headings and the δ-weighted action
        (the expected heading vector), per target (eqs. 12-13's δ_j a_j)."""
        expected = delta @ self.directions  # (B, M, 2)
        return torch.cat((delta, expected), -1).reshape(delta.shape[0], -1)


class CMDMADDPG(MADDPG):
    """MADDPG + the complex memory driver + the δ-weighted critic."""

    config: CmdMaddpgConfig

    def __init__(self, config: MaddpgConfig, env_config: EnvConfig, seed: int = 0) -> None:
        assert isinstance(config, CmdMaddpgConfig)
        self.memory_size = config.memory_size
        self.n_targets = env_config.n_targets
        super().__init__(config, env_config, seed)
        self.estimator = HeadingEstimator(
            env_config, config.delta_alpha, config.delta_beta, config.delta_speed, self.device
        )
        self.memory = torch.zeros(0)

    # ----------------------------------------------------------- ALGO LOGIC: the actor
    def build_actor(self) -> nn.Module:
        c = self.config
        return MemoryActor(self.n_agents, self.obs_dim, self.memory_size, c.hidden, c.shared_actor)

    def actor_logits(self, actor: nn.Module, batch: dict[str, Tensor], nxt: bool) -> Tensor:
        obs = batch["next_obs" if nxt else "obs"].transpose(0, 1)
        memory = batch["next_memory" if nxt else "memory"].transpose(0, 1)
        logits, _ = actor(obs, memory)
        out: Tensor = logits
        return out

    # ------------------------------------------------- ALGO LOGIC: the critic's input
    def critic_extra_dim(self) -> int:
        return delta_dim(self.n_targets)

    def critic_extra(self, batch: dict[str, Tensor], nxt: bool) -> Tensor | None:
        return batch["next_delta" if nxt else "delta"]

    # ------------------------------------------------------ ALGO LOGIC: what is stored
    @classmethod
    def replay_specs(
        cls, config: MaddpgConfig, env_config: EnvConfig
    ) -> dict[str, tuple[int, ...]]:
        assert isinstance(config, CmdMaddpgConfig)
        N, H = env_config.n_uavs, config.memory_size
        E = delta_dim(env_config.n_targets)
        return {
            **super().replay_specs(config, env_config),
            "memory": (N, H),
            "next_memory": (N, H),
            "delta": (E,),
            "next_delta": (E,),
        }

    @classmethod
    def successors(cls, config: MaddpgConfig) -> tuple[tuple[str, str], ...]:
        """``next_delta`` is the next transition's ``delta`` too (the same estimate, from the
        same filter state), except where the episode ended. ``next_memory`` is not the next
        transition's ``memory``: the UAVs after the first in the turn read, at t + 1, what
        the actors wrote after the update that followed step t (``transition``)."""
        extra = (("delta", "next_delta"),) if config.n_step == 1 else ()
        return super().successors(config) + extra

    # ----------------------------------------------------------------------- acting
    def begin(self, n_envs: int) -> None:
        self.memory = torch.zeros(n_envs, self.memory_size, device=self.device)
        self._seen = torch.zeros(n_envs, self.n_agents, self.memory_size, device=self.device)
        self._delta_now: Tensor | None = None

    @torch.no_grad()
    def act(self, obs: Tensor, noise_std: float = 0.0) -> Tensor:
        if self.memory.shape[0] != obs.shape[0]:
            self.begin(obs.shape[0])
        if self._delta_now is None:
            self.estimator.reset(obs)
            self._delta_now = self.estimator.delta
        actor = self.actor
        assert isinstance(actor, MemoryActor)
        logits, self._seen, self.memory = actor.in_turn(obs, self.memory)
        return self._explore(torch.tanh(logits), noise_std)

    @torch.no_grad()
    def transition(self, obs: Tensor, actions: Tensor, out: StepOutput) -> dict[str, Tensor]:
        actor = self.actor
        assert isinstance(actor, MemoryActor)
        assert self._delta_now is not None
        # What acting at t+1 would see: the same in-turn pass on the next observation.
        _, next_seen, _ = actor.in_turn(out.next_obs, self.memory)
        delta, next_delta = self._delta_now, self.estimator.update(out.next_obs)
        batch = super().transition(obs, actions, out)
        batch.update(
            {
                "memory": self._seen,
                "next_memory": next_seen,
                "delta": self.estimator.features(delta),
                "next_delta": self.estimator.features(next_delta),
            }
        )
        self._start_new_episodes(out)
        return batch

    @torch.no_grad()
    def after_step(self, out: StepOutput) -> None:
        self.estimator.update(out.next_obs)
        self._start_new_episodes(out)

    def _start_new_episodes(self, out: StepOutput) -> None:
        """A new episode starts with an empty memory and a uniform δ."""
        done = out.done
        if bool(done.any()):
            self.memory = torch.where(done[:, None], torch.zeros_like(self.memory), self.memory)
            self.estimator.reset(out.obs, done)
        self._delta_now = self.estimator.delta

    def acting_state(self) -> dict[str, Tensor]:
        assert self._delta_now is not None
        e = self.estimator
        return {
            "memory": self.memory,
            "position": e.position,
            "velocity": e.velocity,
            "steps": e.steps,
        }

    def load_acting_state(self, state: dict[str, Tensor]) -> None:
        self.memory = state["memory"]
        self.estimator.position = state["position"]
        self.estimator.velocity = state["velocity"]
        self.estimator.steps = state["steps"]
        self._delta_now = self.estimator.delta
