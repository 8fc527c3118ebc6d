"""The algorithms' config dataclasses, torch-free so that the server can validate runs.

One frozen dataclass per algorithm; every field is declared with ``spec`` (default, docstring,
bounds), validated on construction, and documented in docs/config.md. The learners and the
planner that use them live in ``maddpg``, ``cmd_maddpg`` and ``classical``.
"""

from dataclasses import dataclass
from typing import Any

from swarmdeck.config import spec, validate_fields
from swarmdeck.env.config import EnvConfig

#: UAV-to-target assignment methods of the classical planner.
ASSIGNMENTS = ("hungarian", "greedy", "env")


def reward_mode_field(default: str) -> Any:
    """The ``reward_mode`` field, whose default differs between MADDPG and CMD-MADDPG."""
    return spec(
        default,
        "Reward each UAV learns from: 'global' (the team's mean reward, every UAV alike) or "
        "'global+local' (plus its own partial local terms, §3.4).",
        choices=("global", "global+local"),
    )


@dataclass(frozen=True)
class MaddpgConfig:
    """Hyper-parameters of MADDPG; the defaults are the paper's Table 1 where it gives them."""

    episodes: int = spec(
        20_000, "Training episodes, summed over the parallel envs (Table 1).", lo=1, hi=10_000_000
    )
    actor_lr: float = spec(0.01, "Actor learning rate, Adam (Table 1: 0.01).", lo=1e-6, hi=1.0)
    critic_lr: float = spec(0.01, "Critic learning rate, Adam (Table 1: 0.01).", lo=1e-6, hi=1.0)
    gamma: float = spec(0.95, "Discount factor (Table 1: 0.95).", lo=0.0, hi=1.0)
    batch_size: int = spec(
        1024, "Transitions per gradient update (Table 1: 1024).", lo=1, hi=65_536
    )
    tau: float = spec(0.01, "Soft-update rate of the target networks.", lo=1e-5, hi=1.0)
    hidden: int = spec(
        64, "Width of the two hidden layers of every actor and critic.", lo=4, hi=1024
    )
    buffer_size: int = spec(
        1_000_000, "Replay capacity in transitions (one per env step).", lo=1_000, hi=20_000_000
    )
    n_envs: int = spec(
        128,
        "Environments stepped in parallel to collect experience (128 x 1 update per step: an "
        "update-to-data ratio near MPE's MADDPG, one update per 100 transitions).",
        lo=1,
        hi=65_536,
    )
    updates_per_iteration: int = spec(
        1,
        "Gradient updates after each parallel env step (update-to-data ratio = this / n_envs).",
        lo=1,
        hi=1_000,
    )
    warmup_transitions: int = spec(
        10_000, "Transitions collected before the first update.", lo=0, hi=10_000_000
    )
    noise_start: float = spec(
        0.3, "Std of the Gaussian exploration noise at the start.", lo=0.0, hi=2.0
    )
    noise_end: float = spec(0.05, "Std of the exploration noise after the decay.", lo=0.0, hi=2.0)
    noise_decay: float = spec(
        0.5, "Fraction of the episodes over which the noise decays linearly.", lo=0.0, hi=1.0
    )
    grad_clip: float = spec(0.5, "Max gradient norm per agent and network.", lo=1e-3, hi=1e3)
    action_reg: float = spec(
        1e-3, "Penalty on the actor's squared pre-tanh outputs.", lo=0.0, hi=1.0
    )
    reward_mode: str = reward_mode_field("global")
    zone_penalty_ramp: float = spec(
        0.0,
        "Fraction of the episodes over which the threat-collision and early-warning penalties "
        "the learner is trained on rise linearly from 0 to the environment's values (a "
        "curriculum: fly and capture first, then keep clear); 0: the full penalties from the "
        "start. The reported reward and TEC are always the environment's.",
        lo=0.0,
        hi=1.0,
    )
    shield_fade: float = spec(
        0.0,
        "Fraction of the episodes, at the end of training, over which the share of episodes "
        "that the environment's threat_shield acts in falls linearly from its shield_share to "
        "0 (a curriculum, not the paper's method: learn to fly and capture behind the shield, "
        "then meet the zones' real cost and learn to keep clear without it). Each episode "
        "draws the shield at its start (the metric shielded). Needs threat_shield=true. 0: "
        "the shield acts as configured to the end.",
        lo=0.0,
        hi=1.0,
    )
    zone_replay_share: float = spec(
        0.0,
        "Share of each update's batch drawn from the stored transitions in which some UAV "
        "paid a threat-collision or early-warning penalty (a teammate's ring counts too), the "
        "rest uniformly from the whole replay; 0: uniform sampling (the paper's). On 3a2o "
        "they are about an eighth of the replay late in training, almost all early-warning "
        "steps.",
        lo=0.0,
        hi=1.0,
    )
    shared_actor: bool = spec(
        False,
        "One actor network for every UAV (parameter sharing) instead of one each: every UAV "
        "still acts on its own observation alone (decentralised execution), and the one actor "
        "learns from all of the UAVs' gradients, averaged. The critics stay one per UAV. "
        "False: the paper's separate actors.",
    )
    shared_critic: bool = spec(
        False,
        "One critic network for every UAV (parameter sharing) instead of one each: it reads "
        "the same joint observations and actions (and CMD-MADDPG's δ) for every UAV, plus "
        "that UAV's own observation and action through a weight of their own, and its first "
        "layer's bias is each UAV's own, which tells it whose value it gives. The joint "
        "input's product with the first layer is then computed once per batch instead of "
        "once per UAV, so an update's time grows more slowly with the number of UAVs "
        "(docs/benchmarks.md). The critic learns from all the UAVs' errors, averaged; its "
        "gradient is clipped as one network's. Applies to the zone critics too. Not with "
        "twin_critics. False: the paper's one critic per UAV.",
    )
    twin_critics: bool = spec(
        False,
        "Two critics per UAV, each trained toward the smaller of their two target values "
        "(clipped double Q: TD3, and MATD3 for several agents); the actor follows the first. "
        "False: one critic each (the paper's).",
    )
    target_noise: float = spec(
        0.0,
        "Std of the Gaussian noise added to the target actors' actions in the critics' "
        "targets, clipped to +-target_noise_clip (target policy smoothing, TD3); 0: none "
        "(the paper's).",
        lo=0.0,
        hi=2.0,
    )
    target_noise_clip: float = spec(
        0.5, "Bound on each component of the target-policy smoothing noise.", lo=0.0, hi=2.0
    )
    policy_delay: int = spec(
        1,
        "Critic updates per actor update; the target networks move only with the actor "
        "(TD3 uses 2). 1: the actors and targets move at every update (the paper's).",
        lo=1,
        hi=100,
    )
    n_step: int = spec(
        1,
        "Steps of real reward in each critic target before it bootstraps (n-step returns): "
        "the replay stores each transition with the discounted reward of the next n steps, "
        "cut at the episode's end, and the critic's target is that sum plus gamma^n times the "
        "target critic's value n steps on. Off-policy without correction: the n steps were "
        "taken by the policy that collected them. 1: one-step targets (the paper's).",
        lo=1,
        hi=50,
    )
    zone_critic: bool = spec(
        False,
        "A second critic per UAV for the zones alone (reward decomposition): it learns the "
        "discounted threat-collision and early-warning penalties, the first critic learns "
        "the rest of the reward, and the actor follows their sum, the zones' part scaled by "
        "the zone curriculum (zone_penalty_ramp) when there is one. False: one critic for "
        "the whole reward (the paper's).",
    )
    priority_replay: float = spec(
        0.0,
        "Exponent α of prioritized replay (Schaul et al. 2016): each update draws transition "
        "i with probability proportional to (|TD error| + 0.001)^α, its TD error as last "
        "computed (the largest of its UAVs' critics'; a new transition enters at the largest "
        "priority seen), and weighs its critic loss by the importance weight that undoes the "
        "skew. 0: uniform draws (the paper's); 0.6 is PER's. Not with zone_replay_share.",
        lo=0.0,
        hi=1.0,
    )
    priority_beta: float = spec(
        0.4,
        "Exponent β of prioritized replay's importance weights at the start of training, "
        "raised linearly to 1 (full correction) by its end.",
        lo=0.0,
        hi=1.0,
    )
    symmetry_augment: bool = spec(
        False,
        "Train on every sampled transition seen through a random symmetry of the battlefield: "
        "one of the square arena's 8 rotations and reflections and a random renumbering of "
        "the threat zones, applied to the observations, next observations and actions (the "
        "rewards are unchanged). Multiplies the rare states before a zone entry by up to "
        "8 x K!. MADDPG only: CMD-MADDPG's stored memories cannot be rewritten so. False: "
        "the transitions as collected (the paper's).",
    )
    shield_imitation: float = spec(
        0.0,
        "Weight of an actor loss that teaches the actors the threat shield (shield "
        "distillation; not the paper's method): wherever a sampled transition's move was cut "
        "by the environment's threat_shield, the square of how far the actor's speed command "
        "now exceeds the command of the speed actually flown (read from the next "
        "observation's own speed). It pushes the policy to propose only the moves the shield "
        "lets through, so that it may fly without the shield once trained. Needs "
        "threat_shield=true in training and one-step targets (n_step=1). 0: none.",
        lo=0.0,
        hi=1e4,
    )
    shield_imitation_ramp: bool = spec(
        False,
        "Scale shield_imitation by the zone curriculum's current share (zone_penalty_ramp), "
        "so that the policy learns to fly and capture first and to stop short of the zones "
        "as the zone penalties come in. False: the full weight from the start.",
    )
    shield_imitation_of: str = spec(
        "speed",
        "What shield_imitation teaches on the moves the shield cut. speed: the speed flown "
        "(the loss above). turn: the turn that points the heading along the move the sliding "
        "shield let the UAV fly (read from the own position in the observations at t and t+1, "
        "clipped to the turn rate; needs the environment's shield_slide), the square of how "
        "far the actor's turn command now is from it, on the cut moves whose UAV moved, so "
        "that the policy learns to steer round a zone rather than to slow at its edge. "
        "speed+turn: both. turn and speed+turn need shield_imitation > 0.",
        choices=("speed", "turn", "speed+turn"),
    )
    planner_imitation: float = spec(
        0.0,
        "Weight of an actor loss that teaches the actors the classical planner's moves "
        "(learning from a demonstrator, as DDPGfD does; not the paper's method). In "
        "training, the classical planner with its defaults (incomplete information, the "
        "learners' own) chooses a move for every UAV at every step beside the policy; the "
        "replay stores it with the move flown, which stays the policy's (with its "
        "exploration noise). The loss is the squared distance of each actor's fresh action "
        "to the planner's on the sampled transitions (with planner_imitation_filter, only "
        "where the UAV's critic values the planner's move above the actor's). 0: none.",
        lo=0.0,
        hi=1e4,
    )
    planner_imitation_filter: bool = spec(
        True,
        "The Q-filter of planner_imitation (Nair et al. 2018): teach the planner's move only "
        "on the transitions where the UAV's critic, the others' stored actions held, values "
        "it above the actor's own, so that the policy may leave the planner where it has "
        "learned better. False: teach it on every sampled transition.",
    )
    planner_imitation_zone_trust: float = spec(
        0.0,
        "Where the Q-filter of planner_imitation stands aside: on the transitions whose "
        "stored observation shows the UAV a threat zone with its contact edge (the zone's "
        "radius plus the UAV's) less than this far away, or the UAV inside one, the "
        "planner's move is taught whatever the critic says; further out the filter decides. "
        "Arena units. 0: the filter decides everywhere. Needs planner_imitation > 0 and "
        "planner_imitation_filter.",
        lo=0.0,
        hi=2.0,
    )
    planner_imitation_zone_pure: bool = spec(
        False,
        "Where planner_imitation_zone_trust stands the filter aside, leave the critic out "
        "too: on those transitions the actor's loss is the planner's lesson alone, without "
        "the critic's value of the actor's move, so that nothing pulls the actor off the "
        "planner's detour there; further out the loss is as before. False: the critic's "
        "value counts everywhere. Needs planner_imitation_zone_trust > 0.",
    )
    planner_imitation_zone_weight: float = spec(
        1.0,
        "The lesson's weight where planner_imitation_zone_trust stands the filter aside (the "
        "UAV within its margin of a zone it sees, or inside one), as a multiple of "
        "planner_imitation: above 1 the planner's detours weigh more than its moves further "
        "out, which make most of a batch. 1: the same weight everywhere. Other values need "
        "planner_imitation_zone_trust > 0.",
        lo=0.0,
        hi=1e4,
    )
    planner_imitation_assignment: str = spec(
        "hungarian",
        "Which target the planner of planner_imitation chases with each UAV, as the "
        "classical planner's assignment field: 'hungarian' (its own exact matching of least "
        "total distance, its default), 'greedy', or 'env' (the environment's assignment, "
        "the target each UAV's observation names as its own and whose distance its progress "
        "reward counts). Values other than 'hungarian' need planner_imitation > 0.",
        choices=ASSIGNMENTS,
    )
    planner_imitation_steps: int = spec(
        0,
        "Gradient steps of the actors on planner_imitation's lesson alone after each update, "
        "each on a fresh batch from the replay (its stored planner moves, every pair, no "
        "critic, no filter): the replay holds the states the policy visited, labelled by the "
        "planner, so these steps fit the actors to that aggregate as DAgger does (Ross et al. "
        "2011). Each costs the actors' forward and backward pass and an optimiser step, about "
        "0.4 of an update on 3a2o. 0: the lesson is learned only within the actor's step. "
        "Needs planner_imitation > 0.",
        lo=0,
        hi=100,
    )
    checkpoint_every: int = spec(2_000, "Episodes between checkpoints.", lo=1, hi=10_000_000)
    device: str = spec(
        "cpu", "Torch device for the envs and the networks.", choices=("cpu", "cuda")
    )
    update_dtype: str = spec(
        "float32",
        "Precision of the gradient updates' matrix products. bfloat16: autocast to bfloat16 "
        "(8 bits of mantissa) for the hidden layers of every network in the update, while the "
        "weights, the optimiser state, the gradients, the losses and the output layers (Q "
        "values, pre-tanh actions) stay float32; acting, storing and evaluation are float32 "
        "either way. Meant for CPUs with bfloat16 instructions (AVX512-BF16, AMX) and GPUs; "
        "measured on an AVX512-BF16 CPU only (docs/benchmarks.md: one update 1.3-1.8x "
        "faster at 5-10 UAVs, less or none at 3 and 20). Changes the numbers, so a run is "
        "reproducible only against runs with the same value.",
        choices=("float32", "bfloat16"),
    )

    def __post_init__(self) -> None:
        validate_fields(self)
        if self.priority_replay > 0 and self.zone_replay_share > 0:
            raise ValueError(
                "priority_replay: cannot be combined with zone_replay_share (both choose "
                "what each batch draws); set one of them to 0"
            )
        if self.shared_critic and self.twin_critics:
            raise ValueError(
                "shared_critic: one critic for every UAV cannot be combined with twin_critics "
                "(two per UAV); set one of them to false"
            )
        if self.shield_imitation_ramp and (
            self.shield_imitation == 0 or self.zone_penalty_ramp == 0
        ):
            raise ValueError(
                "shield_imitation_ramp: scales shield_imitation by the zone curriculum; needs "
                f"both > 0, got shield_imitation={self.shield_imitation}, "
                f"zone_penalty_ramp={self.zone_penalty_ramp}"
            )
        if self.shield_imitation_of != "speed" and self.shield_imitation == 0:
            raise ValueError(
                f"shield_imitation_of: {self.shield_imitation_of!r} says what shield_imitation "
                "teaches, and shield_imitation is 0 (nothing is taught); set its weight > 0 "
                "or leave shield_imitation_of at 'speed'"
            )
        if not self.planner_imitation_filter and self.planner_imitation == 0:
            raise ValueError(
                "planner_imitation_filter: filters what planner_imitation teaches, and "
                "planner_imitation is 0 (nothing is taught); set its weight > 0 or leave the "
                "filter at true"
            )
        if self.planner_imitation_zone_trust > 0 and not (
            self.planner_imitation > 0 and self.planner_imitation_filter
        ):
            raise ValueError(
                "planner_imitation_zone_trust: says where the Q-filter of planner_imitation "
                "stands aside; needs planner_imitation > 0 and planner_imitation_filter=true, "
                f"got planner_imitation={self.planner_imitation}, "
                f"planner_imitation_filter={str(self.planner_imitation_filter).lower()}"
            )
        if self.planner_imitation_zone_weight != 1 and self.planner_imitation_zone_trust == 0:
            raise ValueError(
                "planner_imitation_zone_weight: weighs the lesson where "
                "planner_imitation_zone_trust stands the filter aside, and that is 0 (nowhere); "
                "set planner_imitation_zone_trust > 0 or leave planner_imitation_zone_weight at 1"
            )
        if self.planner_imitation_zone_pure and self.planner_imitation_zone_trust == 0:
            raise ValueError(
                "planner_imitation_zone_pure: leaves the critic out where "
                "planner_imitation_zone_trust stands the filter aside, and that is 0 (nowhere); "
                "set planner_imitation_zone_trust > 0 or leave planner_imitation_zone_pure at false"
            )
        if self.planner_imitation_assignment != "hungarian" and self.planner_imitation == 0:
            raise ValueError(
                "planner_imitation_assignment: says which target the planner of "
                "planner_imitation chases, and planner_imitation is 0 (nothing is taught); set "
                "its weight > 0 or leave planner_imitation_assignment at 'hungarian'"
            )
        if self.planner_imitation_steps > 0 and self.planner_imitation == 0:
            raise ValueError(
                "planner_imitation_steps: fits the actors to planner_imitation's lesson, and "
                "planner_imitation is 0 (nothing is taught); set its weight > 0 or leave "
                "planner_imitation_steps at 0"
            )
        if self.shield_imitation > 0 and self.n_step > 1:
            raise ValueError(
                "shield_imitation: needs n_step=1 (the speed flown is read from the next "
                f"observation, which n-step transitions hold n steps on), got n_step={self.n_step}"
            )

    def env_overrides(self) -> dict[str, Any]:
        """The environment fields this algorithm sets (its reward mode)."""
        local = 1.0 if self.reward_mode == "global+local" else 0.0
        return {"local_reward_weight": local, "global_reward_weight": 1.0}


@dataclass(frozen=True)
class CmdMaddpgConfig(MaddpgConfig):
    """MADDPG's fields plus the memory and the δ estimator's."""

    reward_mode: str = reward_mode_field("global+local")
    memory_size: int = spec(32, "Length of the shared memory vector.", lo=1, hi=1024)
    delta_alpha: float = spec(
        0.3, "Position gain of the δ estimator's alpha-beta tracking filter.", lo=0.01, hi=1.0
    )
    delta_beta: float = spec(
        0.05,
        "Velocity gain of the δ estimator's alpha-beta filter (smaller: smoother, "
        "slower to notice a turn).",
        lo=0.001,
        hi=1.0,
    )
    delta_speed: float = spec(
        0.007, "The δ estimator's prior target speed per step (in arena units).", lo=1e-5, hi=1.0
    )

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.symmetry_augment:
            raise ValueError(
                "symmetry_augment: not supported by cmd-maddpg (the shared memories its replay "
                "stores cannot be rewritten through a symmetry); use it with maddpg"
            )


@dataclass(frozen=True)
class ClassicalConfig:
    """The classical planner: what it knows, how it assigns targets, how it steers."""

    full_information: bool = spec(
        False,
        "Plan with the true target and threat positions and every threat zone (an oracle); "
        "false: only what the UAVs observe (fuzzy targets, threat zones inside each UAV's "
        "sensing range).",
    )
    assignment: str = spec(
        "hungarian",
        "UAV-to-target assignment: 'hungarian' (exact minimum total distance, batched), "
        "'greedy' (repeatedly the closest free pair), 'env' (keep the environment's).",
        choices=ASSIGNMENTS,
    )
    reassign_margin: float = spec(
        0.5,
        "Between captures, the assignment changes only when a new one shortens the team's "
        "total UAV-target distance by more than this: the fuzzy positions carry fresh noise "
        "every step, and a small margin lets the UAVs dither between near-equal matchings.",
        lo=0.0,
        hi=1000.0,
    )
    repulsion_gain: float = spec(
        0.4,
        "Gain of the threat-zone (and wall) repulsion; the attraction toward the target has "
        "magnitude 1. The repulsion is gain * (range / gap - 1), gap = distance beyond the "
        "early-warning ring (threat_radius + uav_radius + warning_margin).",
        lo=0.0,
        hi=100.0,
    )
    repulsion_range: float = spec(
        0.15,
        "Distance beyond a threat zone's early-warning ring at which its repulsion starts.",
        lo=1e-3,
        hi=10.0,
    )
    tangential_gain: float = spec(
        1.0,
        "Gain of the sideways push around a threat zone that lies toward the target (the "
        "escape from the potential field's local minima); 0 gives a pure radial field.",
        lo=0.0,
        hi=100.0,
    )
    uav_repulsion_gain: float = spec(
        0.5,
        "Gain of the repulsion between teammates: gain * (range / gap - 1), gap = distance "
        "beyond their early-warning ring (2 * uav_radius + warning_margin).",
        lo=0.0,
        hi=100.0,
    )
    uav_repulsion_range: float = spec(
        0.1,
        "Distance beyond the teammates' early-warning ring (2 * uav_radius + warning_margin) "
        "at which their mutual repulsion starts.",
        lo=1e-3,
        hi=10.0,
    )
    wall_range: float = spec(
        0.05,
        "Distance from the farthest a UAV can fly (arena_half_size - uav_radius) at which the "
        "walls start to repel it, with repulsion_gain.",
        lo=1e-3,
        hi=10.0,
    )
    max_repulsion: float = spec(
        5.0,
        "Cap on each repulsion's magnitude (threat zone, teammate, wall; the attraction is 1), "
        "reached at the latest at the ring: opposing repulsions, as from a zone beside a wall, "
        "then cancel instead of one drowning the attraction and the tangential push.",
        lo=0.0,
        hi=1e6,
    )
    lookahead: float = spec(
        0.0,
        "Steps of estimated target motion to lead the aim by (capped by the UAV's time to "
        "reach the target); the velocity is estimated from the perceived positions, which "
        "are noisy under incomplete information. 0: aim at the perceived position.",
        lo=0.0,
        hi=100.0,
    )

    def __post_init__(self) -> None:
        validate_fields(self)


def check_pairing(config: MaddpgConfig, env_config: EnvConfig) -> None:
    """Refuse a learner's fields that the environment it trains in cannot honour, naming the
    field: the command line, the server and the learner all check the pair before training."""
    owner = type(config).__name__
    if config.shield_imitation > 0 and not env_config.threat_shield:
        raise ValueError(
            f"{owner}.shield_imitation: learns from the moves the threat shield cuts; train "
            "with the environment's threat_shield=true (or set shield_imitation=0)"
        )
    if "turn" in config.shield_imitation_of and not env_config.shield_slide:
        raise ValueError(
            f"{owner}.shield_imitation_of: {config.shield_imitation_of!r} learns the turn of "
            "the moves the sliding shield redirects; train with the environment's "
            "shield_slide=true"
        )
    if config.shield_fade > 0 and not env_config.threat_shield:
        raise ValueError(
            f"{owner}.shield_fade: fades out the threat shield; train with the environment's "
            "threat_shield=true (or set shield_fade=0)"
        )
