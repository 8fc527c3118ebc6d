"""The peer of ``train_throughput.py``: AgileRL's MADDPG trained on swarmdeck ``3a2o``.

Run by ``train_throughput.py`` with the peer's own interpreter (``.venv-peer/bin/python``,
where ``agilerl`` is installed against the same torch 2.13.0; the project's ``.venv`` never
gets it) and ``PYTHONPATH`` set to the repository root, so that it steps the same batched
environment as our trainer. Prints one JSON object on stdout; progress goes to stderr.

The loop is AgileRL's own off-policy multi-agent loop (``agilerl.training.
train_multi_agent_off_policy``) without its logging, evolution and score bookkeeping:
``get_action`` -> env step -> ``MultiAgentTransition`` -> ``ReplayBuffer.add`` -> ``learn``
``n_envs // learn_step`` times per step once ``learning_delay`` transitions are stored. The
environment is our batched ``UAVSwarmEnv`` presented in the vectorised PettingZoo layout that
AgileRL consumes (one ``(n_envs, ...)`` numpy array per agent), which is cheaper for it than
its ``AsyncPettingZooVecEnv`` of ``n_envs`` processes would be on 2 cores.

Matched to our MaddpgConfig: hidden width, batch size, learning rates, gamma, tau, replay
capacity, n_envs, the update-to-data ratio (``learn_step = n_envs // updates_per_iteration``)
and the warm-up (``learning_delay``). AgileRL builds an actor as encoder MLP -> latent ->
head MLP, each with at least one hidden layer, so its actor has three hidden layers of the
width where ours has two; its critic (joint observation -> latent, then latent + joint action
-> hidden -> Q) has exactly our critic's parameter count. Layer norm is off, as in ours.
"""

from __future__ import annotations

import argparse
import gc
import json
import resource
import statistics
import sys
import time
from importlib import metadata
from typing import Any

import numpy as np
import torch
from agilerl.algorithms import MADDPG  # type: ignore[import-not-found, unused-ignore]
from agilerl.components.data import (  # type: ignore[import-not-found, unused-ignore]
    MultiAgentTransition,
    transition_to_tensordict,
)
from agilerl.components.replay_buffer import (  # type: ignore[import-not-found, unused-ignore]
    ReplayBuffer,
)
from agilerl.components.sampler import Sampler  # type: ignore[import-not-found, unused-ignore]
from gymnasium import spaces
from machine import cpu_times, log, others_share

from swarmdeck.algos import CONFIGS
from swarmdeck.env import make

REPEATS = 3
Arrays = dict[str, np.ndarray]
"""One numpy array per agent, keyed by agent name."""


class VectorisedSwarm:
    """Our batched env in the layout of AgileRL's ``PettingZooVecEnv``: dicts of per-agent
    numpy arrays, ``(n_envs, obs_dim)`` observations and ``(n_envs,)`` rewards and flags."""

    def __init__(self, scenario: str, n_envs: int, seed: int, **overrides: Any) -> None:
        self.env = make(scenario, n_envs=n_envs, seed=seed, **overrides)
        # Agent names without "_": AgileRL gives agents called "name_i" one shared network.
        self.agents = [f"uav{i}" for i in range(self.env.n_uavs)]
        self.obs_dim = int(self.env.obs.shape[-1])

    def split(self, values: torch.Tensor) -> Arrays:
        array = values.numpy()
        return {agent: array[:, i] for i, agent in enumerate(self.agents)}

    def reset(self) -> Arrays:
        return self.split(self.env.obs)

    def step(self, actions: Arrays) -> tuple[Arrays, Arrays, Arrays, Arrays, int]:
        """(obs to act on next, next_obs for the replay, rewards, terminated, episodes ended)."""
        joint = torch.from_numpy(np.stack([actions[a] for a in self.agents], 1))
        out = self.env.step(joint.to(torch.float32))
        return (
            self.split(out.obs),
            self.split(out.next_obs),
            self.split(out.reward),
            {a: out.terminated.numpy().astype(np.float32) for a in self.agents},
            int(out.done.sum()),
        )


def build(env: VectorisedSwarm, config: Any) -> Any:
    box = spaces.Box(-np.inf, np.inf, (env.obs_dim,), np.float32)
    observation_spaces = spaces.Dict({a: box for a in env.agents})
    action_spaces = spaces.Dict({a: spaces.Box(-1.0, 1.0, (2,), np.float32) for a in env.agents})
    width = config.hidden
    return MADDPG(
        observation_spaces,
        action_spaces,
        agent_ids=env.agents,
        O_U_noise=False,
        expl_noise=config.noise_start,
        vect_noise_dim=config.n_envs,
        net_config={
            "latent_dim": width,
            "encoder_config": {"hidden_size": [width], "layer_norm": False},
            "head_config": {"hidden_size": [width], "layer_norm": False},
        },
        batch_size=config.batch_size,
        lr_actor=config.actor_lr,
        lr_critic=config.critic_lr,
        learn_step=config.n_envs // config.updates_per_iteration,
        gamma=config.gamma,
        tau=config.tau,
    )


def per_agent(modules: Any, n_agents: int) -> int:
    return int(sum(p.numel() for p in modules.parameters())) // n_agents


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="3a2o")
    parser.add_argument("--warmup-episodes", type=int, required=True)
    parser.add_argument("--episodes", type=int, required=True, help="timed after the warm-up")
    parser.add_argument("--seconds", type=float, default=1.5, help="one timed run of learn()")
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)

    config = CONFIGS["maddpg"]()
    env = VectorisedSwarm(args.scenario, config.n_envs, seed=0, **config.env_overrides())
    n_agents = len(env.agents)
    agent = build(env, config)
    agent.set_training_mode(True)
    memory = ReplayBuffer(max_size=config.buffer_size)
    sampler = Sampler(memory=memory)
    learns_per_step = config.n_envs // agent.learn_step

    # ALGO LOGIC (AgileRL's loop): act, step, store, learn; time from the warm-up's end on.
    obs = env.reset()
    episodes, transitions, updates = 0, 0, 0
    start: tuple[float, int, int, int] | None = None
    cpu_start = None
    t0 = time.perf_counter()
    while episodes < args.warmup_episodes + args.episodes:
        action, raw_action = agent.get_action(obs=obs, infos=None)
        obs_next, next_obs, reward, terminated, ended = env.step(action)
        transition = transition_to_tensordict(
            MultiAgentTransition(
                obs=obs,
                action=raw_action,
                reward=reward,
                next_obs=next_obs,
                done=terminated,
            )
        )
        transition.batch_size = torch.Size([config.n_envs])
        memory.add(transition)
        transitions += config.n_envs
        if len(memory) >= agent.batch_size and memory.counter > config.warmup_transitions:
            for _ in range(learns_per_step):
                agent.learn(sampler.sample(agent.batch_size))
                updates += 1
        obs = obs_next
        episodes += ended
        if ended and start is None and episodes >= args.warmup_episodes:
            start = (time.perf_counter(), transitions, updates, episodes)
            cpu_start = cpu_times()
            log(f"  peer: warm-up done ({episodes} episodes, {time.perf_counter() - t0:.1f} s)")
    end = (time.perf_counter(), transitions, updates, episodes)
    others = others_share(cpu_start)
    assert start is not None
    wall = end[0] - start[0]
    slice_rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024

    # learn() alone, on the replay the loop filled.
    cal, t1 = 0, time.perf_counter()
    while cal < 3 or time.perf_counter() - t1 < 0.3:
        agent.learn(sampler.sample(agent.batch_size))
        cal += 1
    n = max(3, round(args.seconds / ((time.perf_counter() - t1) / cal)))
    per_update: list[float] = []
    cpu_learn = cpu_times()
    for _ in range(REPEATS):
        gc.collect()
        t1 = time.perf_counter()
        for _ in range(n):
            agent.learn(sampler.sample(agent.batch_size))
        per_update.append((time.perf_counter() - t1) / n)

    result = {
        "library": "agilerl",
        "versions": {d: metadata.version(d) for d in ("agilerl", "torch", "tensordict", "numpy")},
        "threads": torch.get_num_threads(),
        "n_agents": n_agents,
        "slice_episodes": end[3] - start[3],
        "slice_transitions": end[1] - start[1],
        "slice_updates": end[2] - start[2],
        "slice_s": wall,
        "transitions_per_s": (end[1] - start[1]) / wall,
        "updates_per_s_in_training": (end[2] - start[2]) / wall,
        "s_per_episode": wall / (end[3] - start[3]),
        "others_cpu": others,
        "learn_s": statistics.median(per_update),
        "learn_repeats_s": per_update,
        "learn_updates_per_repeat": n,
        "learn_others_cpu": others_share(cpu_learn),
        "actor_params_per_agent": per_agent(agent.actors, n_agents),
        "critic_params_per_agent": per_agent(agent.critics, n_agents),
        "peak_rss_bytes": slice_rss,
        "learn_step": agent.learn_step,
        "batch_size": agent.batch_size,
    }
    print(json.dumps(result), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
