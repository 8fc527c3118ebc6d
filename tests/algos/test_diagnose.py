"""``swarmdeck diagnose``: a policy's zone entries and its critic's Q against the realized
return before them."""

import json
import math
from pathlib import Path
from typing import Any

import pytest
import torch
from torch import Tensor

from swarmdeck.algos import CONFIGS
from swarmdeck.algos.maddpg import MADDPG
from swarmdeck.cli import main
from swarmdeck.diagnose import (
    INSIDE,
    LAGS,
    NEAR_CAPTURE,
    Entry,
    Played,
    _conflict_report,
    _inside,
    _shield_report,
    discounted_returns,
    play,
)
from swarmdeck.env import make
from swarmdeck.env.core import UAVSwarmEnv
from tests.algos.rollout import train_tiny


def test_discounted_returns_stay_within_each_episode() -> None:
    reward = torch.tensor([[[1.0], [2.0]], [[1.0], [2.0]], [[1.0], [2.0]]])  # (T=3, B=2, N=1)
    live = torch.tensor([[True, True], [True, True], [True, False]])  # env 1 ended after t=1
    returns = discounted_returns(reward, live, gamma=0.5)
    assert returns[:, 0, 0].tolist() == [1 + 0.5 + 0.25, 1 + 0.5, 1.0]
    assert returns[:, 1, 0].tolist() == [2 + 1.0, 2.0, 0.0]


def test_the_rows_inside_a_zone_are_those_after_the_entry_while_it_lasts() -> None:
    T = 10
    q = torch.arange(T, dtype=torch.float32).reshape(T, 1, 1) * -1.0  # Q_t = -t
    reward = torch.full((T, 1, 1), -4.0)
    live = torch.ones(T, 1, dtype=torch.bool)
    live[8:] = False  # the episode ended after step 7
    entries = [Entry(step=2, uav=0, env=0, target_distance=0.5, steps_inside=4)]
    played = Played(entries, q, reward, live, torch.tensor([1.0]))
    returns = discounted_returns(reward, live, gamma=0.5)
    report = _inside(played, q - returns, returns, gamma=0.5)
    assert set(report["td_error_inside"]) == {f"{k}_inside" for k in INSIDE}

    def median(part: str, key: str) -> float:
        value = report[part][key]
        assert value is not None
        return value["median"]

    # 1 step inside: row 3 (the observation after step 2, the entering step).
    assert median("q_minus_return_inside", "1_inside") == pytest.approx(
        -3.0 - float(returns[3, 0, 0])
    )
    assert median("td_error_inside", "1_inside") == pytest.approx(-3.0 - (-4.0 - 2.0))
    assert median("return_inside", "3_inside") == pytest.approx(float(returns[5, 0, 0]))
    assert report["q_minus_return_inside"]["5_inside"] is None  # it left after 4 steps
    played.entries[0].steps_inside = 6  # now inside through row 7, the episode's last
    report = _inside(played, q - returns, returns, gamma=0.5)
    assert report["q_minus_return_inside"]["5_inside"] is not None
    assert report["td_error_inside"]["5_inside"] is None  # row 8 lies past the episode


class FlyStraight(MADDPG):
    """A learner whose policy is full speed ahead, never turning (its critic is untrained)."""

    def act(self, obs: Tensor, noise_std: float = 0.0) -> Tensor:
        actions = torch.zeros(*obs.shape[:2], 2)
        actions[..., 0] = 1.0
        return actions


def two_still_worlds(n_threats: int) -> UAVSwarmEnv:
    """Two 3a2o environments of 40 steps with standing targets, to place things in."""
    still: dict[str, Any] = {"target_max_speed": 0.0, "target_min_speed": 0.0}
    return make(
        "3a2o", n_envs=2, seed=0, auto_reset=False, n_threats=n_threats, max_steps=40, **still
    )


def test_play_finds_each_entry_where_the_environment_counts_one() -> None:
    # Two environments. In env 0 UAV 0 flies east through a zone centred on its path; in env 1
    # the zone lies off every UAV's path. The contact radius is 0.09 + 0.05 = 0.14, so UAV 0,
    # starting at x = -0.3 with 0.02 per step, is inside from x > -0.14: after its 9th step
    # (step 8), for 13-14 steps.
    env = two_still_worlds(n_threats=1)
    uavs = [[-0.3, 0.0], [-0.9, 0.5], [-0.9, -0.5]]
    targets = [[0.9, 0.9], [0.9, -0.9], [0.9, 0.0]]
    env.place(
        uav_pos=torch.tensor([uavs, uavs]),
        uav_heading=torch.zeros(2, 3),
        target_pos=torch.tensor([targets, targets]),
        threat_pos=torch.tensor([[[0.0, 0.0]], [[0.0, 0.75]]]),
    )
    learner = FlyStraight(CONFIGS["maddpg"](hidden=8, buffer_size=1000), env.config)
    played = play(learner, env)
    assert [(e.env, e.uav, e.step) for e in played.entries] == [(0, 0, 8)]
    entry = played.entries[0]
    assert 13 <= entry.steps_inside <= 14
    x = -0.3 + 0.02 * 9  # where UAV 0 was at the entry
    assert entry.target_distance == pytest.approx(0.9 - x, abs=1e-4)
    assert played.episode_tec.tolist() == [1.0, 0.0]  # the environment's own count
    assert played.q.shape == played.reward.shape == (40, 2, 3)
    assert bool(played.live.all())  # both episodes ran to the step limit


def test_play_finds_each_conflict_where_the_environment_counts_one() -> None:
    # UAVs 0 and 1 fly head on along y = 0 from x = -0.3 and 0.3, closing 0.04 a step: in
    # contact (closer than 2 * 0.05) after their 13th step (step 12) for 5 steps, while they
    # pass. In env 0 UAV 0 first captures target 0 at x = -0.05 (capture radius 0.12) after
    # its 7th step (step 6); in env 1 that target lies off every path and nothing is captured.
    env = two_still_worlds(n_threats=0)
    uavs = [[-0.3, 0.0], [0.3, 0.0], [-0.9, -0.5]]
    targets = [[0.9, 0.9], [0.9, -0.9], [-0.9, 0.9]]
    env.place(
        uav_pos=torch.tensor([uavs, uavs]),
        uav_heading=torch.tensor([[0.0, math.pi, 0.0]] * 2),
        target_pos=torch.tensor([[[-0.05, 0.0], *targets[1:]], targets]),
    )
    learner = FlyStraight(CONFIGS["maddpg"](hidden=8, buffer_size=1000), env.config)
    played = play(learner, env)
    assert [(c.env, c.uavs, c.step) for c in played.conflicts] == [(0, (0, 1), 12), (1, (0, 1), 12)]
    assert [c.steps_in_contact for c in played.conflicts] == [5, 5]
    assert played.episode_conflicts is not None
    assert played.episode_conflicts.tolist() == [1.0, 1.0]  # the environment's own count
    captured, missed = played.conflicts
    assert captured.capture_gap == 12 - 6
    assert missed.capture_gap is None
    assert not missed.same_target  # UAV i starts on target i mod 3
    # The pair meets at x = 0: env 1's nearest free target is (0.9, 0.9) or (-0.9, 0.9).
    assert missed.target_distance == pytest.approx(math.hypot(0.9, 0.9), abs=1e-4)
    # A stand-in for Q - G that names its cell: 100 t + u + 10,000 b at row t, UAV u, env b.
    t = torch.arange(played.q.shape[0], dtype=torch.float32)[:, None, None]
    bias = 100 * t + torch.arange(3.0) + 10_000 * torch.arange(2.0)[:, None]
    report = _conflict_report(played, episodes=2, bias=bias)
    assert report["count"] == 2
    assert report["per_episode"] == report["env_per_episode"] == 1.0
    assert report["near_capture_share"] == 0.0  # 6 steps from the capture: not "at" it
    assert NEAR_CAPTURE < 6
    assert report["capture_gap"]["n"] == 1
    # 5 steps before the onset at step 12: row 7 of UAVs 0 and 1 in both envs.
    before = report["q_minus_return"]["5_before"]
    assert before["n"] == 4
    assert before["mean"] == pytest.approx((700 + 701 + 10_700 + 10_701) / 4)
    assert before["median"] == pytest.approx((701 + 10_700) / 2)
    twelve = report["q_minus_return"]["12_before"]  # row 0: the first observation
    assert twelve["mean"] == pytest.approx((0 + 1 + 10_000 + 10_001) / 4)


@pytest.mark.parametrize("slide", [True, False])
def test_play_sees_the_shield_cut_and_redirect_a_move_at_a_zone(slide: bool) -> None:
    # UAV 0 flies east at y = 0 past a zone centred 0.1 off its path, inside the contact
    # radius 0.14: the shield cuts its moves there (and with the slide sends it round the
    # zone, off the heading it keeps commanding). The other UAVs fly far from the zone.
    fields: dict[str, Any] = {
        "n_threats": 1,
        "max_steps": 40,
        "target_max_speed": 0.0,
        "target_min_speed": 0.0,
        "threat_shield": True,
        "shield_slide": slide,
    }
    env = make("3a2o", n_envs=1, seed=0, auto_reset=False, **fields)
    env.place(
        uav_pos=torch.tensor([[[-0.3, 0.0], [-0.9, 0.5], [-0.9, -0.5]]]),
        uav_heading=torch.zeros(1, 3),
        target_pos=torch.tensor([[[0.9, 0.9], [0.9, -0.9], [0.9, 0.0]]]),
        threat_pos=torch.tensor([[[0.0, 0.1]]]),
    )
    learner = FlyStraight(CONFIGS["maddpg"](hidden=8, buffer_size=1000), env.config)
    played = play(learner, env)
    assert played.entries == []
    assert played.shield is not None
    cut = played.shield["cut"]  # (T, B, N)
    assert bool(cut[:, 0, 0].any())
    assert not bool(cut[:, 0, 1:].any())
    steered = cut & played.shield["moved"]
    report = _shield_report(played.shield, played.live, env.config)
    assert report["moves"] == 40 * 3
    assert report["cut_share"] == pytest.approx(float(cut.sum()) / (40 * 3))
    assert report["speed_command_cut"]["mean"] == pytest.approx(1.0)  # full speed ahead
    assert report["speed_flown_cut"]["mean"] < 1.0
    if slide:
        # Commanded never to turn, it flew round the zone: the gap is the turn it flew.
        assert bool(steered[:, 0, 0].any())
        turn = played.shield["flown_turn"][steered]
        assert report["turn_gap_cut"]["mean"] == pytest.approx(float(turn.abs().mean()))
        assert report["turn_gap_cut"]["mean"] > 0.05
    else:  # a stopped move's direction is the heading's: there is no turn to measure
        assert report["slide"] is False
        assert report["turn_gap_cut"] is None


#: Zones an untrained policy runs into within an episode.
WIDE_ZONES = ("threat_radius=0.3", "max_steps=100")


@pytest.fixture(scope="module")
def checkpoints(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A tiny trained run of each learner."""
    runs = {}
    for name, algo, extra in (
        ("maddpg", "maddpg", ()),
        ("cmd-maddpg", "cmd-maddpg", ()),
        ("sliding", "cmd-maddpg", ("threat_shield=true", "shield_slide=true", *WIDE_ZONES)),
    ):
        out = tmp_path_factory.mktemp(name)
        train_tiny(out, algo, "twin_critics=true", *extra)
        runs[name] = out
    return runs


@pytest.mark.parametrize("algo", ["maddpg", "cmd-maddpg"])
def test_the_command_line_reports_entries_and_the_critics_bias(
    algo: str, checkpoints: dict[str, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    capsys.readouterr()
    argv = ["diagnose", "--checkpoint", str(checkpoints[algo]), "--episodes", "64", "--json"]
    assert main(argv) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["algo"] == algo
    assert report["episodes"] == 64
    assert report["tec"] == pytest.approx(report["env_tec"])  # its entries are tec's
    biases = report["critic"]["q_minus_return"]
    assert math.isfinite(biases["all_steps"]["median"])
    assert set(biases) == {"all_steps", *(f"{lag}_before_entry" for lag in LAGS)}
    inside = report["critic"]["td_error_inside"]
    assert set(inside) == {f"{k}_inside" for k in INSIDE}
    if report["entries"] > 0:
        assert report["steps_inside"]["mean"] >= 1
    assert "shield" not in report  # trained without the shield
    conflicts = report["conflicts"]
    assert conflicts["per_episode"] == pytest.approx(conflicts["env_per_episode"])
    assert 0.0 <= conflicts["same_target_share"] <= 1.0
    assert set(conflicts["q_minus_return"]) == {f"{lag}_before" for lag in LAGS}
    assert main(argv[:-1]) == 0  # and as text
    text = capsys.readouterr().out
    assert "zone entries in 64 episodes" in text
    assert "UAV-UAV conflicts:" in text
    assert "steps before a conflict, either UAV's Q - G" in text


def test_a_shield_trained_policy_is_played_with_its_shield_and_its_gap_reported(
    checkpoints: dict[str, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    capsys.readouterr()
    argv = ["diagnose", "--checkpoint", str(checkpoints["sliding"]), "--episodes", "16"]
    assert main([*argv, "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    shield = report["shield"]
    assert shield["slide"] is True
    assert shield["moves"] == 16 * 100 * 3  # every UAV's every step of every episode
    assert shield["cut_share"] > 0  # wide zones and an untrained policy
    assert report["entries"] == 0  # played with the shield, as trained
    assert shield["turn_gap_cut"]["n"] > 0
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "threat shield (as trained, sliding)" in text
    assert "|turn command - turn along the path flown| on a cut move" in text


@pytest.mark.parametrize(
    ("extra", "message"),
    [(["--episodes", "0"], "episodes: expected integer >= 1"), ([], "no checkpoint.pt")],
)
def test_bad_arguments_name_the_problem(
    extra: list[str], message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["diagnose", "--checkpoint", str(tmp_path), *extra]) == 2
    assert message in capsys.readouterr().err
