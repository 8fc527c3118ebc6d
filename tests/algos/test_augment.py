"""``symmetry_augment``: a transition seen through a symmetry is one the environment makes."""

import dataclasses
import math

import pytest
import torch
from torch import Tensor

from swarmdeck.algos import CONFIGS, LEARNERS
from swarmdeck.algos.augment import D4, SymmetryAugment
from swarmdeck.env import scenario_config
from swarmdeck.env.config import EnvConfig
from swarmdeck.env.core import UAVSwarmEnv
from swarmdeck.env.dynamics import HEADINGS, obs_dim
from tests.algos.rollout import explore_and_store

B = 64


def world_config(ego: bool) -> EnvConfig:
    """5 zones and a wide sensing range, so that most zones are seen; targets that never turn
    and no position noise, so that the world's own randomness is itself symmetric."""
    return dataclasses.replace(
        scenario_config("3a2o"),
        n_threats=5,
        sensing_range=1.0,
        target_turn_prob=0.0,
        target_position_noise=0.0,
        threat_ego_features=ego,
        threat_contact_features=ego,
    )


def transformed(g: Tensor, v: Tensor) -> Tensor:
    """(B, P, 2) planar vectors through the matrix g (2, 2)."""
    return v @ g.T


def heading_index(g: Tensor, index: Tensor) -> Tensor:
    """The heading index each of ``index`` maps to under g."""
    directions = torch.tensor(HEADINGS)
    mapped = directions[index] @ g.T  # (..., 2)
    nearest: Tensor = (mapped[..., None, :] - directions).norm(dim=-1).argmin(-1)
    return nearest


def twin_worlds(
    config: EnvConfig, element: int, order: Tensor
) -> tuple[UAVSwarmEnv, UAVSwarmEnv, Tensor, Tensor]:
    """A random battlefield and its image under D4[element] with zones renumbered by
    ``order`` (new slot k is old slot order[k]): both envs and both first observations."""
    g = torch.tensor(D4[element])
    first = UAVSwarmEnv(config, n_envs=B, seed=3, auto_reset=False)
    second = UAVSwarmEnv(config, n_envs=B, seed=3, auto_reset=False)
    uav_pos = first.uav_pos.clone()
    heading = first.uav_heading.clone()
    target_pos = first.target_pos.clone()
    target_heading = first.state["target_heading"].T.clone()
    threat_pos = first.threat_pos.clone()
    threat_pos[: B // 2, 0] = uav_pos[: B // 2, 0] + 0.05  # half the envs: UAV 0 inside zone 0
    obs = first.place(uav_pos, heading, target_pos, target_heading, threat_pos)
    direction = transformed(g, torch.stack((heading.cos(), heading.sin()), -1))
    image = second.place(
        transformed(g, uav_pos),
        torch.atan2(direction[..., 1], direction[..., 0]),
        transformed(g, target_pos),
        heading_index(g, target_heading),
        transformed(g, threat_pos)[:, order],
    )
    return first, second, obs, image


@pytest.mark.parametrize("ego", [False, True])
@pytest.mark.parametrize("element", range(8))
def test_a_transition_through_a_symmetry_is_the_image_worlds_transition(
    ego: bool, element: int
) -> None:
    config = world_config(ego)
    order = torch.tensor([3, 0, 4, 1, 2])
    first, second, obs, image = twin_worlds(config, element, order)
    augment = SymmetryAugment(config, torch.device("cpu"))
    elements = torch.full((B,), element)
    orders = order.expand(B, -1)
    visible = obs[..., augment.layout["threat_visible"]]
    assert 0.2 < visible.mean() < 1.0  # the zones' parts are exercised, seen and unseen
    torch.testing.assert_close(augment.observation(obs, elements, orders), image)

    generator = torch.Generator().manual_seed(0)
    for _ in range(6):  # a few steps of random flight, targets moving
        actions = torch.rand(B, 3, 2, generator=generator) * 2 - 1
        out = first.step(actions)
        image_out = second.step(augment.action(actions, elements))
        torch.testing.assert_close(
            augment.observation(out.next_obs, elements, orders), image_out.next_obs
        )
        torch.testing.assert_close(out.reward, image_out.reward)


def test_the_identity_changes_nothing_and_each_element_is_undone_by_its_inverse() -> None:
    config = world_config(ego=True)
    augment = SymmetryAugment(config, torch.device("cpu"))
    obs = torch.randn(8, 3, augment.layout["threat_heading_contact"].stop)
    identity = torch.arange(5).expand(8, -1)
    torch.testing.assert_close(
        augment.observation(obs, torch.zeros(8, dtype=torch.long), identity), obs
    )
    matrices = torch.tensor(D4)
    inverse = torch.tensor(
        [int(((matrices - m.T).abs().sum((1, 2)) < 1e-6).nonzero()) for m in matrices]
    )
    elements = torch.arange(8)
    order = torch.stack([torch.randperm(5) for _ in range(8)])
    there = augment.observation(obs, elements, order)
    back = augment.observation(there, inverse, order.argsort(1))
    torch.testing.assert_close(back, obs)
    actions = torch.randn(8, 3, 2)
    torch.testing.assert_close(augment.action(augment.action(actions, elements), inverse), actions)


def test_the_learner_trains_on_rewritten_batches_and_rewards_stay() -> None:
    env_config = dataclasses.replace(scenario_config("3a2o"), threat_ego_features=True)
    config = CONFIGS["maddpg"](hidden=16, buffer_size=1000, batch_size=32, symmetry_augment=True)
    learner = LEARNERS["maddpg"](config, env_config)
    assert isinstance(learner.augment, SymmetryAugment)
    env = UAVSwarmEnv(env_config, n_envs=16, seed=0)
    explore_and_store(learner, env, steps=4, noise_std=0.5)
    seen: list[tuple[dict[str, Tensor], dict[str, Tensor]]] = []
    rewrite = learner.augment

    def spy(batch: dict[str, Tensor], generator: torch.Generator) -> dict[str, Tensor]:
        result = rewrite(batch, generator)
        seen.append((batch, result))
        return result

    learner.augment = spy  # type: ignore[assignment]
    learner.update()
    ((batch, result),) = seen
    assert not torch.equal(batch["obs"], result["obs"])
    assert not torch.equal(batch["action"], result["action"])
    torch.testing.assert_close(batch["reward"], result["reward"])
    # Speeds, the time and the zones' edge distances (as a set) are invariant.
    torch.testing.assert_close(batch["action"][..., 0], result["action"][..., 0])
    edge = rewrite.layout["threat_edge_distance"]
    torch.testing.assert_close(
        batch["obs"][..., edge].sort(-1).values, result["obs"][..., edge].sort(-1).values
    )
    assert math.isfinite(learner.update()["critic_loss"])


def test_cmd_maddpg_refuses_it_naming_the_field() -> None:
    with pytest.raises(ValueError, match="symmetry_augment"):
        CONFIGS["cmd-maddpg"](symmetry_augment=True)
    assert CONFIGS["maddpg"](symmetry_augment=True).symmetry_augment


def test_the_planners_stored_move_is_rewritten_as_the_move_flown() -> None:
    config = world_config(ego=False)
    augment = SymmetryAugment(config, torch.device("cpu"))
    obs = torch.randn(B, 3, obs_dim(config))
    move, taught = torch.rand(2, B, 3, 2) * 2 - 1
    batch = {"obs": obs, "next_obs": obs, "action": move, "teacher_action": taught}
    out = augment(batch, torch.Generator().manual_seed(0))
    element, _ = augment.draw(B, torch.Generator().manual_seed(0))  # the same draw
    torch.testing.assert_close(out["action"], augment.action(move, element))
    torch.testing.assert_close(out["teacher_action"], augment.action(taught, element))
    assert not torch.equal(out["teacher_action"], taught)  # the reflections flipped turns
