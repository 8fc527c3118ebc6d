"""``swarmdeck planner-filter``: where near the zones a learner's critic would take the
classical planner's move, as the training's Q-filter decides."""

import json
import math
from pathlib import Path
from typing import Any

import pytest
import torch
from torch import Tensor

from swarmdeck import planner_filter as module
from swarmdeck.algos import planner_imitation
from swarmdeck.algos.configs import MaddpgConfig
from swarmdeck.algos.maddpg import MADDPG
from swarmdeck.cli import main
from swarmdeck.env import make
from swarmdeck.env.config import EnvConfig
from swarmdeck.planner_filter import EDGES, bin_names, edge_bin
from tests.algos.rollout import train_tiny


def test_each_distance_falls_in_its_bin() -> None:
    names = bin_names()
    assert names == ["inside", "[0, 0.05)", "[0.05, 0.1)", "[0.1, 0.2)", ">= 0.2", "none visible"]
    distance = torch.tensor([-0.3, -1e-4, 0.0, 0.049, 0.05, 0.15, 0.2, 0.33, math.inf])
    assert edge_bin(distance).tolist() == [0, 0, 1, 1, 2, 3, 4, 4, len(EDGES) + 1]


class TurnLover(MADDPG):
    """A learner that flies straight at full speed and whose critic values an action by its
    turn alone: the filter keeps the planner's move exactly where the planner turns left."""

    def act(self, obs: Tensor, noise_std: float = 0.0) -> Tensor:
        return self.straight(obs.shape[0], obs.shape[1])

    def actor_logits(self, actor: Any, batch: dict[str, Tensor], nxt: bool) -> Tensor:
        b, n = batch["obs"].shape[:2]
        return torch.atanh(self.straight(b, n).clamp(-0.999, 0.999)).transpose(0, 1)

    def own_action_value(
        self, batch: dict[str, Tensor], stored_in: Tensor, actions: Tensor, stored_own: Any = None
    ) -> Tensor:
        return actions[..., 1]

    @staticmethod
    def straight(b: int, n: int) -> Tensor:
        actions = torch.zeros(b, n, 2)
        actions[..., 0] = 1.0
        return actions


SCENE: dict[str, Any] = {"max_steps": 40}
EPISODES, SEED = 8, 5


def expected_by_bin() -> dict[str, list[tuple[float, float]]]:
    """Each bin's planner moves (speed, turn), found apart from the module: the same episodes flown
    straight, the planner beside, and the nearest zone's contact edge from the true
    positions, a zone seen when its centre lies within sensing_range + threat_radius."""
    env = make("3a2o", n_envs=EPISODES, seed=SEED, auto_reset=False, **SCENE)
    c, teacher = env.config, planner_imitation.teacher(env.config)
    moves: dict[str, list[tuple[float, float]]] = {name: [] for name in bin_names()}
    running = [True] * EPISODES
    for _ in range(c.max_steps):
        taught = teacher.act(env)
        for b in range(EPISODES):
            for i in range(c.n_uavs):
                if not running[b]:
                    continue
                centres = (env.threat_pos[b] - env.uav_pos[b, i]).norm(dim=-1).tolist()
                seen = [d for d in centres if d <= c.sensing_range + c.threat_radius]
                edge = min(seen) - c.threat_radius - c.uav_radius if seen else math.inf
                if edge == math.inf:
                    name = "none visible"
                elif edge < 0:
                    name = "inside"
                else:
                    lower = max(e for e in EDGES if e <= edge)
                    name = bin_names()[EDGES.index(lower) + 1]
                moves[name].append((float(taught[b, i, 0]), float(taught[b, i, 1])))
        out = env.step(TurnLover.straight(EPISODES, c.n_uavs))
        running = [r and not d for r, d in zip(running, out.done.tolist(), strict=True)]
        if not any(running):
            break
    return moves


def test_the_verdicts_are_the_filters_at_each_distance(monkeypatch: pytest.MonkeyPatch) -> None:
    env_config = EnvConfig(max_steps=SCENE["max_steps"])
    learner = TurnLover(MaddpgConfig(hidden=16), env_config, seed=0)
    saved = {"algo": "maddpg", "scenario": "3a2o", "env_config": SCENE}
    monkeypatch.setattr(module, "load_learner", lambda checkpoint: (learner, saved))
    report = module.planner_filter(Path("unused"), EPISODES, seed=SEED)
    moves = expected_by_bin()
    total = sum(len(m) for m in moves.values())
    assert report["uav_steps"] == total
    assert sum(1 for m in moves.values() if m) >= 3  # straight flights pass near some zones
    for row in report["bins"]:
        mine = [turn for _, turn in moves[row["bin"]]]
        speeds = [speed for speed, _ in moves[row["bin"]]]
        assert row["uav_steps"] == len(mine)
        assert row["share"] == pytest.approx(len(mine) / total)
        if not mine:
            assert row["kept"] is None
            assert row["speed_over_planner"] is None
            assert row["turn_gap"] is None
            continue
        left = [t for t in mine if t > 0]  # the critic rates a left turn above straight on
        assert row["kept"] == pytest.approx(len(left) / len(mine))
        assert row["planner_minus_actor_q"] == pytest.approx(sum(mine) / len(mine), abs=1e-5)
        # The gap: (1 - planner speed)^2 + planner turn^2; kept means a left turn.
        if left:
            assert row["gap_kept"] >= min(t * t for t in left) - 1e-5
        # Its parts: the actor flies straight at full speed (0.999 after its tanh).
        over = sum(0.999 - v for v in speeds) / len(speeds)
        assert row["speed_over_planner"] == pytest.approx(over, abs=1e-4)
        assert row["turn_gap"] == pytest.approx(sum(abs(t) for t in mine) / len(mine), abs=1e-4)
    kept_steps = sum(1 for m in moves.values() for _, turn in m if turn > 0)
    assert report["kept"] == pytest.approx(kept_steps / total)


def test_a_learner_that_always_agrees_keeps_nothing(monkeypatch: pytest.MonkeyPatch) -> None:
    class Indifferent(TurnLover):
        def own_action_value(
            self,
            batch: dict[str, Tensor],
            stored_in: Tensor,
            actions: Tensor,
            stored_own: Any = None,
        ) -> Tensor:
            return torch.zeros(actions.shape[:2])  # every move is worth the same

    learner = Indifferent(MaddpgConfig(hidden=16), EnvConfig(max_steps=10), seed=0)
    saved = {"algo": "maddpg", "scenario": "3a2o", "env_config": {"max_steps": 10}}
    monkeypatch.setattr(module, "load_learner", lambda checkpoint: (learner, saved))
    report = module.planner_filter(Path("unused"), 4)
    assert report["kept"] == 0.0  # the filter needs the planner's move strictly above
    assert all(row["kept"] in (None, 0.0) for row in report["bins"])


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A tiny CMD-MADDPG run with the planner's lesson."""
    out = tmp_path_factory.mktemp("lesson")
    train_tiny(out, "cmd-maddpg", "planner_imitation=1")
    return out


def test_the_command_line_reports_every_bin(
    checkpoint: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    capsys.readouterr()
    argv = ["planner-filter", "--checkpoint", str(checkpoint), "--episodes", "8"]
    assert main([*argv, "--noise", "0.05", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["algo"] == "cmd-maddpg"
    assert report["noise"] == 0.05
    assert [row["bin"] for row in report["bins"]] == bin_names()
    assert sum(row["uav_steps"] for row in report["bins"]) == report["uav_steps"] > 0
    assert sum(row["share"] for row in report["bins"]) == pytest.approx(1.0)
    assert 0.0 <= report["kept"] <= 1.0
    weighted = sum(row["kept"] * row["uav_steps"] for row in report["bins"] if row["uav_steps"])
    assert weighted / report["uav_steps"] == pytest.approx(report["kept"], abs=1e-5)
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "the filter keeps the planner's move on" in text
    assert "| nearest zone's contact edge |" in text
    assert "| speed: actor - planner | turn: abs(actor - planner) |" in text


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--episodes", "0"], "episodes: expected integer >= 1"),
        (["--noise", "2"], "noise: expected a number in [0, 1]"),
        ([], "no checkpoint.pt"),
    ],
)
def test_bad_arguments_name_the_problem(
    extra: list[str], message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["planner-filter", "--checkpoint", str(tmp_path), *extra]) == 2
    assert message in capsys.readouterr().err
