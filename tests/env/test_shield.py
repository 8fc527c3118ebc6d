"""The threat shield (EnvConfig.threat_shield): moves cut short at a zone's contact edge."""

import math

import pytest
import torch

from swarmdeck.env import make
from swarmdeck.env.config import evaluation_fields
from swarmdeck.env.dynamics import obs_layout
from tests.env.conftest import act, hand_env

#: The contact distance of a UAV and a zone of the default sizes (0.05 + 0.09).
REACH = 0.14


def fly_east(
    shield: bool, steps: int, shield_margin: float = 1e-4
) -> tuple[list[float], float, float]:
    """A UAV at the origin flying east at full speed at a zone 0.305 ahead: its x after each
    step, and the episode's tec and shield_steps."""
    env = hand_env(
        [[0.0, 0.0]],
        [[-0.8, 0.8]],
        threat_pos=[[0.305, 0.0]],
        max_steps=steps,
        threat_shield=shield,
        shield_margin=shield_margin,
    )
    xs = []
    for _ in range(steps):
        out = env.step(act((1.0, 0.0)))
        xs.append(env.uav_pos[0, 0, 0].item())
    assert out.episode is not None
    return xs, out.episode["tec"][0].item(), out.episode["shield_steps"][0].item()


def test_a_move_into_a_zone_stops_at_its_contact_edge_and_is_counted() -> None:
    unshielded, tec, interventions = fly_east(False, 12)
    assert tec == 1.0
    assert interventions == 0.0
    xs, tec, interventions = fly_east(True, 12)
    edge = 0.305 - REACH  # 0.165: eight full steps stay short of it, the ninth would cross
    assert xs[:8] == pytest.approx(unshielded[:8], abs=1e-6)
    assert all(x <= edge for x in xs)
    assert xs[-1] == pytest.approx(edge, abs=2e-4)
    assert tec == 0.0
    assert interventions == 4.0  # steps 9-12: each move is cut (to nothing from step 10)


def test_a_wider_shield_margin_stops_the_move_that_much_sooner() -> None:
    xs, tec, interventions = fly_east(True, 12, shield_margin=0.03)
    stop = 0.305 - REACH - 0.03  # 0.135: six full steps stay short of it, the seventh not
    assert xs[:6] == pytest.approx([0.02 * k for k in range(1, 7)], abs=1e-6)
    assert xs[-1] == pytest.approx(stop, abs=1e-6)
    assert tec == 0.0
    assert interventions == 6.0


def test_the_heading_change_stands_and_a_cut_move_reports_the_speed_flown() -> None:
    env = hand_env([[0.15, 0.0]], [[-0.8, 0.8]], threat_pos=[[0.3, 0.0]], threat_shield=True)
    obs = env.step(act((1.0, 0.5))).obs  # a half turn left while flying at the zone
    assert env.uav_heading[0, 0].item() == pytest.approx(0.5 * math.pi / 4, abs=1e-6)
    gap = (env.uav_pos[0, 0] - torch.tensor([0.3, 0.0])).norm().item()
    assert gap >= REACH
    flown = (env.uav_pos[0, 0] - torch.tensor([0.15, 0.0])).norm().item()
    assert 0.0 < flown < 0.02
    speed = obs[0, 0, obs_layout(env.config)["own_speed"]]
    assert speed.item() == pytest.approx(flown / 0.02, abs=1e-4)


def test_a_move_along_or_away_from_a_zone_is_left_alone() -> None:
    # Flying north past the zone, 0.15 from its centre at the closest (reach 0.14), then away.
    env = hand_env(
        [[0.45, -0.05]],
        [[-0.8, 0.8]],
        threat_pos=[[0.3, 0.0]],
        uav_heading=[math.pi / 2],
        max_steps=4,
        threat_shield=True,
    )
    for expected in ([0.45, -0.03], [0.45, -0.01], [0.45, 0.01]):
        env.step(act((1.0, 0.0)))
        assert env.uav_pos[0, 0].tolist() == pytest.approx(expected, abs=1e-6)
    out = env.step(act((1.0, -1.0)))  # a right turn to heading 45 degrees: away from it
    assert out.episode is not None
    assert out.episode["shield_steps"][0].item() == 0.0


def test_a_uav_already_inside_a_zone_is_free_to_fly_out_or_on() -> None:
    env = hand_env(
        [[0.25, 0.0]], [[-0.8, 0.8]], threat_pos=[[0.3, 0.0]], max_steps=2, threat_shield=True
    )
    env.step(act((1.0, 0.0)))  # deeper in: not cut
    assert env.uav_pos[0, 0, 0].item() == pytest.approx(0.27, abs=1e-6)
    out = env.step(act((1.0, 0.0)))
    assert out.episode is not None
    assert out.episode["shield_steps"][0].item() == 0.0


@pytest.mark.parametrize("slide", [False, True])
def test_random_flight_never_enters_a_zone_with_the_shield(slide: bool) -> None:
    # Spawns keep every UAV out of the zones; with the shield none ever gets in.
    counts = {}
    for shield in (False, True):
        env = make("3a2o", n_envs=64, seed=3, threat_shield=shield, shield_slide=shield and slide)
        gen = torch.Generator().manual_seed(0)
        tec = zone_steps = interventions = 0.0
        for _ in range(300):
            actions = torch.rand(64, 3, 2, generator=gen) * 2 - 1
            actions[..., 0] = 1.0  # full speed: random headings into whatever lies ahead
            out = env.step(actions)
            if out.episode is not None:
                tec += out.episode["tec"][out.done].sum().item()
                zone_steps += out.episode["zone_steps"][out.done].sum().item()
                interventions += out.episode["shield_steps"][out.done].sum().item()
        counts[shield] = (tec, zone_steps, interventions)
    assert counts[False][0] > 10
    assert counts[False][2] == 0.0
    assert counts[True][:2] == (0.0, 0.0)
    assert counts[True][2] > 0
    assert bool((env.uav_pos.abs() <= env.config.arena_half_size - env.config.uav_radius).all())


def glance(slide: bool, steps: int) -> tuple[list[list[float]], float, float, list[float]]:
    """A UAV flying east at full speed, 0.07 north of the line through a zone's centre 0.3
    ahead, its heading held: its positions, the episode's tec and shield_steps, and the
    speed it observes after each step."""
    env = hand_env(
        [[0.0, 0.07]],
        [[-0.8, 0.8]],
        threat_pos=[[0.3, 0.0]],
        max_steps=steps,
        threat_shield=True,
        shield_slide=slide,
    )
    column = obs_layout(env.config)["own_speed"]
    path, speeds = [], []
    for _ in range(steps):
        out = env.step(act((1.0, 0.0)))
        path.append(env.uav_pos[0, 0].tolist())
        speeds.append(out.obs[0, 0, column].item())
    assert out.episode is not None
    return path, out.episode["tec"][0].item(), out.episode["shield_steps"][0].item(), speeds


def test_a_sliding_shield_flies_round_a_zone_where_the_stopping_one_sticks() -> None:
    stuck, tec, _, _ = glance(False, 40)
    assert tec == 0.0
    assert stuck[-1][0] < 0.3 - 0.1  # held at the zone's western edge
    path, tec, cuts, speeds = glance(True, 40)
    assert tec == 0.0
    assert cuts > 0
    assert path[-1][0] > 0.3 + 0.1  # past the zone, east of it
    reach = 0.14 + 1e-4  # contact distance and the default margin
    gaps = [math.dist(p, (0.3, 0.0)) for p in path]
    assert min(gaps) >= reach - 1e-5  # never inside the margin circle
    # A slid move flies less than the command, and the UAV observes what it flew.
    moves = [math.dist(a, b) for a, b in zip([[0.0, 0.07], *path], path, strict=False)]
    slid = [i for i, m in enumerate(moves) if m < 0.02 - 1e-6]
    assert slid
    assert all(moves[i] > 0.0 for i in slid)
    assert speeds[slid[0]] == pytest.approx(moves[slid[0]] / 0.02, abs=1e-4)


def test_a_move_straight_at_a_zone_has_nothing_to_slide_and_stops() -> None:
    stopped, slid = (
        hand_env(
            [[0.15, 0.0]],
            [[-0.8, 0.8]],
            threat_pos=[[0.3, 0.0]],
            threat_shield=True,
            shield_slide=slide,
        )
        for slide in (False, True)
    )
    for env in (stopped, slid):
        env.step(act((1.0, 0.0)))
    assert slid.uav_pos[0, 0].tolist() == pytest.approx(stopped.uav_pos[0, 0].tolist(), abs=1e-6)


def test_a_sliding_shield_needs_the_shield_and_goes_with_it() -> None:
    with pytest.raises(ValueError, match=r"EnvConfig.shield_slide: .*needs threat_shield=true"):
        make("3a2o", shield_slide=True)
    trained = {"threat_shield": True, "shield_slide": True, "shield_margin": 0.02}
    assert evaluation_fields(trained, {"threat_shield": False}) == {
        "threat_shield": False,
        "shield_margin": 0.02,
    }


def test_a_sensing_range_that_misses_reachable_zones_is_refused() -> None:
    with pytest.raises(ValueError, match=r"EnvConfig.sensing_range: threat_shield needs"):
        make("3a2o", threat_shield=True, sensing_range=0.05)
    make("3a2o", threat_shield=False, sensing_range=0.05)  # fine without the shield
    make("3a2o", threat_shield=True, sensing_range=0.1)
    with pytest.raises(ValueError, match=r"sensing_range: .*\+ shield_margin \(0.12"):
        make("3a2o", threat_shield=True, sensing_range=0.1, shield_margin=0.05)


def test_a_shield_penalty_is_paid_at_every_cut_move_and_needs_the_shield() -> None:
    env = hand_env(
        [[0.0, 0.0]],
        [[-0.8, 0.8]],
        threat_pos=[[0.305, 0.0]],
        threat_shield=True,
        shield_penalty=2.0,
    )
    paid = [
        env.step(act((1.0, 0.0))).reward_terms["threat_collision"][0, 0].item() for _ in range(10)
    ]
    assert paid == pytest.approx([0.0] * 8 + [-2.0, -2.0])
    with pytest.raises(ValueError, match=r"EnvConfig.shield_penalty: only paid with threat_shield"):
        make("3a2o", shield_penalty=1.0)


def test_the_shield_leaves_a_battlefield_without_zones_alone() -> None:
    plain, shielded = (
        hand_env([[0.0, 0.0]], [[0.5, 0.0]], threat_shield=shield) for shield in (False, True)
    )
    for env in (plain, shielded):
        env.step(act((1.0, 0.3)))
    assert torch.equal(plain.uav_pos, shielded.uav_pos)


def test_a_shield_share_shields_about_that_share_of_the_episodes_and_no_other() -> None:
    env = make("3a2o", n_envs=400, seed=5, threat_shield=True, shield_share=0.25)
    gen = torch.Generator().manual_seed(0)
    ended: dict[bool, list[tuple[float, float]]] = {True: [], False: []}
    for _ in range(150):
        on = env.state["shield_on"].clone()  # the running episodes' draws
        actions = torch.rand(400, 3, 2, generator=gen) * 2 - 1
        actions[..., 0] = 1.0
        out = env.step(actions)
        if out.episode is not None:
            for i in out.done.nonzero().squeeze(1).tolist():
                ended[bool(on[i])].append(
                    (out.episode["tec"][i].item(), out.episode["shield_steps"][i].item())
                )
    shielded, free = ended[True], ended[False]
    assert 0.18 < len(shielded) / (len(shielded) + len(free)) < 0.32
    assert sum(t for t, _ in shielded) == 0.0
    assert sum(c for _, c in shielded) > 0
    assert sum(t for t, _ in free) > 0
    assert sum(c for _, c in free) == 0.0


def test_a_shield_share_needs_the_shield_and_leaves_the_spawns_alone() -> None:
    with pytest.raises(ValueError, match=r"EnvConfig.shield_share: .*needs threat_shield=true"):
        make("3a2o", shield_share=0.5)
    full, plain = make("3a2o", n_envs=8, seed=2, threat_shield=True), make("3a2o", n_envs=8, seed=2)
    assert torch.equal(full.state["threat_pos"], plain.state["threat_pos"])
    assert bool(full.state["shield_on"].all())
