"""Seeds, auto-reset through masks, spawning rules, devices and the compiled step."""

from typing import Any

import pytest
import torch

from swarmdeck.env import make


def rollout(seed: int, steps: int = 60, **kwargs: object) -> list[torch.Tensor]:
    env = make("3a2o", n_envs=8, seed=seed, **kwargs)  # type: ignore[arg-type]
    actions = torch.Generator().manual_seed(0)
    frames = [env.obs.clone()]
    for _ in range(steps):
        out = env.step(torch.rand(8, 3, 2, generator=actions) * 2 - 1)
        frames += [out.obs.clone(), out.reward.clone(), env.uav_pos.clone()]
    return frames


def test_same_seed_same_trajectories() -> None:
    a, b = rollout(7), rollout(7)
    assert all(torch.equal(x, y) for x, y in zip(a, b, strict=True))


def test_different_seeds_differ() -> None:
    a, b = rollout(7), rollout(8)
    assert not torch.equal(a[0], b[0])
    assert not torch.equal(a[-1], b[-1])


def test_finished_environments_reset_on_their_own_and_report_metrics() -> None:
    env = make("3a2o", n_envs=6, seed=2, max_steps=10)
    hover = torch.full((6, 3, 2), -1.0)  # nobody moves: no capture can end an episode early
    for _ in range(9):
        out = env.step(hover)
        assert out.episode is None
    out = env.step(hover)
    assert bool(out.truncated.all())
    assert out.episode is not None
    assert out.episode["episode_length"].tolist() == [10.0] * 6
    assert env.t.tolist() == [0] * 6
    assert not torch.equal(out.obs, out.next_obs)  # next_obs ends the old episode
    time_index = env.obs_dim - 1
    assert out.next_obs[..., time_index].tolist() == [[1.0] * 3] * 6
    assert out.obs[..., time_index].tolist() == [[0.0] * 3] * 6


def test_reset_mask_only_touches_masked_environments() -> None:
    env = make("3a2o", n_envs=4, seed=3)
    for _ in range(5):
        env.step(torch.zeros(4, 3, 2))
    before = env.uav_pos.clone()
    env.reset(torch.tensor([False, True, False, False]))
    after = env.uav_pos
    assert torch.equal(before[[0, 2, 3]], after[[0, 2, 3]])
    assert not torch.equal(before[1], after[1])
    assert env.t.tolist() == [5, 0, 5, 5]


def test_threat_zones_never_spawn_on_uavs_or_targets() -> None:
    env = make("10a5o", n_envs=512, seed=9)
    c = env.config
    uav_gap = (env.threat_pos[:, :, None] - env.uav_pos[:, None]).norm(dim=-1)
    target_gap = (env.threat_pos[:, :, None] - env.target_pos[:, None]).norm(dim=-1)
    assert uav_gap.min().item() >= c.threat_radius + c.uav_radius + c.warning_margin - 1e-6
    assert target_gap.min().item() >= c.threat_radius + c.target_radius + c.warning_margin - 1e-6
    uav_pairs = (env.uav_pos[:, :, None] - env.uav_pos[:, None]).norm(dim=-1)
    uav_pairs = uav_pairs + torch.eye(10) * 10
    assert uav_pairs.min().item() >= 2 * c.uav_radius + c.warning_margin - 1e-6
    assert env.uav_pos.abs().max().item() <= 1.0 - c.uav_radius


def test_threat_zones_move_between_episodes_not_within() -> None:
    env = make("3a2o", n_envs=2, seed=1, max_steps=5)
    first = env.threat_pos.clone()
    for _ in range(4):
        env.step(torch.zeros(2, 3, 2))
        assert torch.equal(env.threat_pos, first)
    env.step(torch.zeros(2, 3, 2))
    assert not torch.equal(env.threat_pos, first)


def test_crowded_arena_is_refused_with_a_clear_error() -> None:
    with pytest.raises(ValueError, match="too crowded"):
        make("3a2o", n_uavs=64, n_targets=64, uav_radius=0.2)


def test_wrong_action_shape_is_refused() -> None:
    env = make("3a2o", n_envs=2)
    with pytest.raises(ValueError, match=r"actions: expected shape \(2, 3, 2\)"):
        env.step(torch.zeros(2, 2))


@pytest.mark.slow
@pytest.mark.parametrize(
    "shield",
    [
        {},
        # Every optional branch of the step at once (each compile costs 25-60 s of the suite):
        # the shield drawn per episode, its slide, and the UAVs' separation layer.
        {"threat_shield": True, "shield_share": 0.5, "shield_slide": True, "uav_separation": True},
    ],
    ids=["plain", "half-shielded-sliding-separated"],
)
def test_compiled_step_matches_eager_to_float_rounding(shield: dict[str, Any]) -> None:
    eager = rollout(5, steps=30, max_steps=12, **shield)
    compiled = rollout(5, steps=30, max_steps=12, compile=True, **shield)
    for x, y in zip(eager, compiled, strict=True):
        torch.testing.assert_close(x, y, atol=1e-4, rtol=1e-4)


def test_an_unreset_environment_reports_its_end_once() -> None:
    env = make("3a2o", n_envs=1, seed=0, max_steps=3, auto_reset=False)
    ends = []
    for _ in range(6):
        out = env.step(torch.zeros(1, 3, 2))
        ends.append(bool(out.done[0]))
    assert ends == [False, False, True, False, False, False]


def test_path_length_is_the_distance_flown_not_commanded() -> None:
    env = make(
        "3a2o", n_envs=1, seed=0, max_steps=5, auto_reset=False, n_uavs=1, n_targets=1, n_threats=0
    )
    env.place(
        uav_pos=torch.tensor([[[0.95, 0.0]]]),
        uav_heading=torch.zeros(1, 1),
        target_pos=torch.tensor([[[-0.5, 0.5]]]),
    )
    for _ in range(5):
        out = env.step(torch.tensor([[[1.0, 0.0]]]))  # full speed into the wall
    assert out.episode is not None
    assert out.episode["path_length"][0].item() == pytest.approx(0.0, abs=1e-6)


def test_metrics_survive_the_auto_reset_that_follows_them() -> None:
    env = make("3a2o", n_envs=1, seed=0, max_steps=2, n_uavs=1, n_targets=1, n_threats=1)
    env.place(
        uav_pos=torch.tensor([[[0.0, 0.0]]]),
        target_pos=torch.tensor([[[0.8, 0.8]]]),
        threat_pos=torch.tensor([[[0.05, 0.0]]]),
    )
    env.step(torch.tensor([[[-1.0, 0.0]]]))
    out = env.step(torch.tensor([[[-1.0, 0.0]]]))
    assert out.episode is not None
    assert bool(out.done[0])
    episode = {name: value[0].item() for name, value in out.episode.items()}
    assert episode["tec"] == 1.0
    assert episode["early_warnings"] == 1.0
    assert episode["reward"] <= -2 * env.config.threat_penalty  # two steps inside the zone
    assert float(env.state["ep_tec"][0]) == 0.0  # the new episode starts at zero
