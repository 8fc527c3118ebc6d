"""A PettingZoo ``ParallelEnv`` over one battlefield (requires ``swarmdeck[pettingzoo]``).

Agents are ``uav_0 .. uav_{N-1}``; observations are float32 vectors in the order of
``swarmdeck.env.dynamics.obs_layout``; actions are ``Box(-1, 1, (2,))``: speed command and
turn-rate command. Per PettingZoo's convention an agent leaves ``agents`` when the episode
ends (every target captured: terminated; step limit: truncated) and ``reset`` starts anew.
"""

from typing import Any, ClassVar

import numpy as np
import torch
from gymnasium import spaces
from pettingzoo import ParallelEnv

from swarmdeck.env.config import EnvConfig
from swarmdeck.env.core import UAVSwarmEnv

AgentID = str
ObsDict = dict[AgentID, np.ndarray]


class UAVParallelEnv(ParallelEnv[AgentID, np.ndarray, np.ndarray]):  # type: ignore[misc]
    """One environment of ``UAVSwarmEnv`` behind the PettingZoo parallel API."""

    metadata: ClassVar[dict[str, Any]] = {
        "name": "swarmdeck_uav_v0",
        "render_modes": [],
        "is_parallelizable": True,
    }

    def __init__(self, config: EnvConfig, seed: int | None = None) -> None:
        self.config = config
        self._seed = seed
        self.possible_agents = [f"uav_{i}" for i in range(config.n_uavs)]
        self.agents: list[AgentID] = []
        self.render_mode = None
        self._env = UAVSwarmEnv(config, n_envs=1, seed=seed, auto_reset=False)
        bound = np.full(self._env.obs_dim, np.inf, dtype=np.float32)
        self._observation_space = spaces.Box(-bound, bound, dtype=np.float32)
        self._action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)

    def observation_space(self, agent: AgentID) -> spaces.Box:
        """Every UAV's observation space."""
        return self._observation_space

    def action_space(self, agent: AgentID) -> spaces.Box:
        """Every UAV's action space: (speed command, turn-rate command) in [-1, 1]."""
        return self._action_space

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[ObsDict, dict[AgentID, dict[str, Any]]]:
        """Start a new episode; a seed re-seeds the battlefield's random streams."""
        if seed is not None:
            self._env = UAVSwarmEnv(self.config, n_envs=1, seed=seed, auto_reset=False)
        obs = self._env.reset()
        self.agents = list(self.possible_agents)
        return self._split(obs[0]), {agent: {} for agent in self.agents}

    def step(
        self, actions: dict[AgentID, np.ndarray]
    ) -> tuple[
        ObsDict,
        dict[AgentID, float],
        dict[AgentID, bool],
        dict[AgentID, bool],
        dict[AgentID, dict[str, Any]],
    ]:
        """Step every live UAV; a UAV missing from ``actions`` hovers (speed 0, no turn)."""
        if not self.agents:
            raise RuntimeError("step() called after the episode ended; call reset() first")
        joint = np.zeros((1, self.config.n_uavs, 2), dtype=np.float32)
        joint[..., 0] = -1.0
        for agent, action in actions.items():
            if agent not in self.possible_agents:
                raise ValueError(f"actions: unknown agent {agent!r}")
            joint[0, self.possible_agents.index(agent)] = np.asarray(action, dtype=np.float32)
        out = self._env.step(torch.from_numpy(joint))
        terminated, truncated = bool(out.terminated[0]), bool(out.truncated[0])
        rewards = out.reward[0].tolist()
        obs = self._split(out.next_obs[0])
        infos: dict[AgentID, dict[str, Any]] = {}
        for i, agent in enumerate(self.agents):
            infos[agent] = {name: float(term[0, i]) for name, term in out.reward_terms.items()}
            if out.episode is not None:
                infos[agent]["episode"] = {k: float(v[0]) for k, v in out.episode.items()}
        reward_dict = {agent: float(rewards[i]) for i, agent in enumerate(self.agents)}
        terminations = dict.fromkeys(self.agents, terminated)
        truncations = dict.fromkeys(self.agents, truncated)
        if terminated or truncated:
            self.agents = []
        return obs, reward_dict, terminations, truncations, infos

    def state(self) -> np.ndarray:
        """The global state: every UAV's observation, concatenated."""
        return self._env.obs[0].reshape(-1).numpy().astype(np.float32)

    def close(self) -> None:
        """Nothing to release."""

    def _split(self, obs: torch.Tensor) -> ObsDict:
        array = obs.numpy().astype(np.float32)
        return {agent: array[i] for i, agent in enumerate(self.possible_agents)}
