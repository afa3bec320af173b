"""Frozen configuration dataclasses for the environment and for training.

Every number the environment uses lives here, with its unit in the comment. Derived values
are properties, never written back. Overrides come from `with_overrides(cfg, ["a.b=1"])`,
parsed once onto the tree, so the CLIs need no flag per field.
"""

from __future__ import annotations

import dataclasses
import enum
import json
import typing
from dataclasses import dataclass, field
from typing import Any


class CurriculumStage(enum.IntEnum):
    """The three stages of the guided curriculum, then done."""

    TERRAIN = 1
    GUIDE = 2
    PERTURB = 3
    DONE = 4


@dataclass(frozen=True)
class SimConfig:
    """Physics and control timing."""

    control_hz: float = 120.0  # policy/control rate (Hz); the paper's 120 Hz
    substeps: int = 2  # physics steps per control step; timestep = 1 / (control_hz * substeps)
    solver_iterations: int = 4  # Newton iterations (speed/accuracy trade)
    ls_iterations: int = 8  # line-search iterations
    impl: str = "jax"  # MJX implementation ("jax"; "warp" where mujoco_warp is installed)
    model_dir: str = ""  # folder holding scene.xml/biped.xml; "" = the repo's models/mjcf
    # Sole spheres per foot: 4 (the corners: issue 2's robot and every committed policy's) or
    # 6 (a pair midway between heel and toe as well). With the corners alone a heel or toe
    # pair drops into a slot narrower than the foot (d1's 4 cm between stones) and the foot
    # pivots on the other, where a flat sole would span it; with a middle pair, any one pair
    # over a slot leaves two to hold the sole level. Making the foot's box collide instead
    # would cost far more: MJX tests a geom against every heightfield cell under its
    # bounding sphere, some 170 for the box against 2-3 for a sphere. The state's 8 contacts
    # stay the corners'. Not in the paper.
    sole_spheres: int = 4

    @property
    def control_dt(self) -> float:
        """Seconds per control step."""
        return 1.0 / self.control_hz

    @property
    def timestep(self) -> float:
        """Seconds per physics step."""
        return self.control_dt / self.substeps


@dataclass(frozen=True)
class GaitConfig:
    """The hand-designed target walk (gait.py): a sagittal-plane IK trajectory."""

    step_time: float = 0.5  # s per step (one segment); 0.5 s x 0.5 m = 1 m/s
    step_length: float = 0.5  # m, foot displacement per step
    hip_height: float = 0.78  # m, hip-pitch axis above the ground during the walk (a crouch)
    foot_lift: float = 0.08  # m, peak swing-foot clearance
    link: bool = True  # restart the target at the landing foot's segment (False: "no link")

    @property
    def speed(self) -> float:
        """Walking speed the target trajectory implies (m/s)."""
        return self.step_length / self.step_time


@dataclass(frozen=True)
class RewardWeights:
    """Weight w and sharpness c of each term w * exp(-c * e) (act: w * sum(a^2)).

    The paper gives no numbers. These follow DeepMimic's proportions (imitation terms
    dominate, task term second): pos and goal carry most of the reward so the guided
    robot is rewarded for following the target walk at the goal speed; base keeps the
    trunk upright; vel and step are small shaping terms; act is a small torque penalty
    (at most 0.024 per step with 12 saturated actions, about 2% of the maximal reward).
    """

    goal_w: float = 0.30
    goal_c: float = 2.0  # per (m/s)^2 of heading-velocity error
    pos_w: float = 0.30
    pos_c: float = 1.0  # per rad^2 summed over 12 joints
    vel_w: float = 0.10
    vel_c: float = 0.005  # per (rad/s)^2 summed over 12 joints
    base_w: float = 0.20
    base_c: float = 10.0  # per m^2 of height error + rad^2 of roll and pitch
    step_w: float = 0.10
    step_c: float = 20.0  # per m^2 of left/right step-length difference
    act_w: float = -0.002  # per unit action^2 (actions in [-1, 1])
    # Not in the paper (0 = off, its six terms): holding the path's line, the base's lateral
    # offset from the centreline and its yaw against the path heading. The paper leaves the
    # line to stage 2's gantry, whose lateral spring and yaw hold the policy never sees; the
    # steps policies lean on them and, unguided, walk off a solid corridor 3-9 m in (RESULTS.md,
    # "why the steps policies fall on solid ground too"). A weight here pays the policy for
    # the line itself. c = 10: 0.1 m off or 0.1 rad keeps 90% of it, 0.3 m or 0.3 rad 41%.
    line_w: float = 0.0
    line_c: float = 10.0  # per m^2 of lateral offset + rad^2 of yaw error
    # Not in the paper (0 = off): a cost, per control step, for sole corners standing over
    # an edge (sensing.corners_over_edge: a toe past a stone, a heel short of it), w times
    # the share of each touching foot's four corners over one, summed over both feet. The
    # steps policies fall after a touchdown with one corner on the stone, and past the solid
    # start land with a toe or heel pair off it 74% of the time (RESULTS.md, "where the steps
    # policy's feet land"); the paper pays for the target walk's joint angles but nothing for
    # where a foot lands. w <= 0; at -0.2 a foot half off costs 0.1 a step, half the most
    # that line_w 0.2 pays for the line.
    foothold_w: float = 0.0


@dataclass(frozen=True)
class GuideConfig:
    """PD guide forces (never observed by the policy), scaled by the env's guide level f."""

    base_kp_lin: tuple[float, float, float] = (0.0, 1500.0, 4000.0)  # N/m on (forward, lateral, z)
    base_kd_lin: tuple[float, float, float] = (500.0, 200.0, 300.0)  # N s/m
    base_kp_rot: tuple[float, float, float] = (400.0, 400.0, 200.0)  # N m/rad (roll, pitch, yaw)
    base_kd_rot: tuple[float, float, float] = (40.0, 40.0, 20.0)  # N m s/rad
    joint_kp: float = 150.0  # N m/rad on each of the 12 joints
    joint_kd: float = 5.0  # N m s/rad
    on_base: bool = True  # apply the base wrench
    on_joints: bool = True  # apply the joint PD ("guide on base only" sets False)
    # Not in the paper (0 = no cap, its PD): the most the gantry may lift, as a fraction of
    # the robot's weight (N / N), whatever f. Stage-2 policies on gaps hang 34-55% of their
    # weight on it, a flat walker that walks unguided 2-4% (guide.effort, RESULTS.md): a
    # capped lift leaves the guide's balance and progress help but not the weight.
    max_lift: float = 0.0
    # Not in the paper (0 = no cap): the most forward force the gantry may apply along the
    # path, as a fraction of the weight (braking is left alone). At f 0.275 the steps
    # policy forked under two successes walks 59.2% of d10 guided and 8.9% without the
    # forward damper, on about 3% of its weight pushed forward (RESULTS.md): a capped push
    # leaves the rest of the guide but asks the policy for its own speed.
    max_push: float = 0.0
    # Not in the paper either (0 = no cap): the most righting torque (roll and pitch together)
    # the gantry may apply, as a lever arm in m times the weight (N m / N). Under max_lift the
    # gaps policy still falls unguided and keeps 17% of its guided walk on the wrench alone,
    # 0.2% on the joint PD alone: it leans on the balance (RESULTS.md). The centre of mass
    # stands 0.76 m above the soles, so 0.02 holds a lean of 1.5 deg against gravity; the
    # uncapped pitch and roll gains (400 N m/rad against gravity's 0.76 m x 414 N = 316 N m
    # per rad of lean) hold any lean while f > 0.79.
    max_righting: float = 0.0
    # Not in the paper (0 = the paper: both guides scale with f): the guide level at which
    # the gantry's gains reach zero, falling linearly from full at f 1, while the joint PD
    # keeps f. The gaps policies lean on the wrench, not the joint PD (RESULTS.md): fading
    # the wrench first leaves the joint PD as the last help, the one they must take over.
    base_zero_at: float = 0.0
    initial_level: float = 1.0  # f at the start (1 = full gains)


@dataclass(frozen=True)
class PerturbConfig:
    """Random impulses on the base."""

    rate_hz: float = 2.5  # mean impulses per second (Bernoulli per control step)
    duration_steps: int = 1  # control steps an impulse lasts
    # The torque components' range as a share of p: U(-s p, s p) N m. 1 is the paper's words
    # ("each of the 6 DOF from U(-p, p)"), which on this 42 kg robot make the torques the
    # push's bulk: at p = 1000, 1000 N m for 8.3 ms would spin the free robot at 7-22 rad/s
    # about each axis where 1000 N moves it 0.2-0.3 m/s (benchmarks/push_impulse.py). 0 = forces
    # only. Not in the paper, which gives no duration and no separate torque scale.
    torque_scale: float = 1.0
    initial_magnitude: float = 50.0  # p at the start (N on forces, N m on torques)


@dataclass(frozen=True)
class TerrainConfig:
    """Which terrain and how its tile grid is laid out."""

    kind: str = "flat"  # one of mjx_biped.terrain.TERRAINS
    layout: str = "train"  # "train" (two artifacts) or "eval" (seven)
    n_levels: int = 10  # rows of the tile grid: difficulties 1..n_levels
    levels: tuple[int, ...] = ()  # explicit difficulties for the rows instead (eval: one level)
    n_variants: int = 8  # columns: random samples per difficulty
    seed: int = 0  # terrain generation seed
    initial_difficulty: int = 1  # d at the start (1..12)


@dataclass(frozen=True)
class TerminationConfig:
    """When an episode ends."""

    min_height: float = 0.55  # m, base above the walking surface; lower is a fall
    max_tilt: float = 0.8  # rad, roll or pitch beyond this is a fall
    max_lateral: float = 0.0  # m off the path centreline that ends it (0 = off; pits do it)
    time_limit: float = 20.0  # s per episode
    end_margin: float = 0.0  # m before the path end that already counts as reaching it
    # A thigh, shank or foot box with its long axis more than leg_depth inside the terrain
    # is a fall. Only the sole spheres collide (a few small contact geoms keep MJX fast), so
    # without this a shank passes through a hurdle bar, a foot lands astride one, the bar
    # through its box between the soles, and a foot kicked into a stair riser goes through
    # it (a 2 cm sphere pushed at 100 N passes a one-cell riser in MuJoCo and MJX alike,
    # and MJX then lifts it out on top of the step): no robot can, and the paper's (every
    # link colliding) could not. leg_depth 4 cm: at 0 the soft sole contacts' sinking and
    # the foot box's 1 cm overhang past the soles already end guided walks (the full guide
    # carries a zero-action robot over 0% of d4 stairs at 0, 44% at 2 cm, 100% at 4 cm),
    # while at 4 cm the blind stairs policy's climb through the risers still ends at 9.8%
    # of d10 and the flat policies walk as before (benchmarks/RESULTS.md, "Legs inside the
    # terrain"). termination.leg_in_terrain=false gives the rules of earlier commits.
    leg_in_terrain: bool = True
    leg_depth: float = 0.04  # m below the surface a probe point may be before it counts


@dataclass(frozen=True)
class PathObsConfig:
    """An optional path command appended to the 51-number state (sensing.path_ahead).

    The paper's robot learns where the path goes from its depth image; without the camera
    (the CPU profile, blind GPU runs) the state says nothing of it, and a robot walking
    perfectly straight leaves the flat d10 path at its first bend, 10.5% of the evaluation
    distance (benchmarks/blind_ceiling.py). With lookahead distances set, the state gains the centreline point that far
    past the robot's progress, (x, y) in the heading frame, per distance. () = off: the
    paper's 51 numbers.
    """

    lookahead: tuple[float, ...] = ()  # m along the path past the robot's progress

    @property
    def size(self) -> int:
        """Numbers this adds to the state."""
        return 2 * len(self.lookahead)


@dataclass(frozen=True)
class DepthConfig:
    """The 48x48 depth sensor on the base (sensing.py): a gimballed pinhole camera.

    It follows the base in translation and yaw, with roll and pitch held fixed. The defaults
    put it 0.2 m ahead of and 0.1 m above the base origin (about 1.0 m above the ground),
    pitched 70 deg down with a 110 deg vertical field of view: its field spans 15 deg (top
    edge) to 125 deg (bottom edge, 55 deg below the horizontal looking back) below the
    horizontal ahead. On the guided zero-action walk, every 20 Hz image from 0.5 s on
    (`python benchmarks/depth_coverage.py --terrain flat --difficulty 1`, and `--terrain
    stairs --difficulty 10`; seed 0): both feet in view in 78 of 78 moments on flat d1 and in
    123 of 158 on stairs d10: all 122 in which it walks, 1 of the 36 in which the guide drags
    it down the second flight leaning forward with both ankles over 0.4 m (up to 0.75 m)
    behind the base, where its own torso hides the feet from this mount. Terrain in range
    at least 1.07 m ahead of the base at every moment (median 1.90 m on flat, 1.47 m on
    stairs), more than two 0.5 m steps. The old 65 deg / 100 deg saw both feet in 24 of 78
    and 26 of 158. benchmarks/RESULTS.md has the sweep; docs/depth.png shows the view.
    (Measured with 80 march samples; rerun at 48, commit 0c4ca92: the same figures.)
    """

    enabled: bool = True
    width: int = 48  # pixels
    height: int = 48  # pixels
    hfov_deg: float = 60.0  # horizontal field of view
    vfov_deg: float = 110.0  # vertical field of view
    pitch_deg: float = 70.0  # optical axis below the horizontal
    offset: tuple[float, float, float] = (0.2, 0.0, 0.1)  # m from the base origin, heading frame
    near: float = 0.25  # m, depth 0 (closer reads 0)
    far: float = 2.0  # m, depth 1 (farther or no hit reads 1)
    rate_hz: float = 20.0  # image updates per second (held in between)
    # Heightfield samples along each ray's march (benchmarks/depth_march.py; RESULTS.md).
    # 40 (was 48, before that 80), with march_band: pixels within 1 cm of mj_ray at d10
    # 99.31% (hurdles) to 99.91% (gaps), the worst terrain as good as 48 samples over all of
    # near..far (99.30%, hurdles), and every terrain ahead of 40 without it (99.02-99.52%).
    march_samples: int = 40
    # March each ray only where it is inside the height band (lowest..highest surface) of
    # the terrain within `far` of the camera, instead of over all of near..far: the same
    # samples closer together (sensing.march_heightfield).
    march_band: bool = True
    # Then narrow each ray's march to where its first crossing can lie: the segments (of
    # this many over its band part) that straddle the terrain's height bounds near them,
    # from the first straddling one up to the first wholly below it
    # (sensing.crossing_window). 0: off; else at least ceil((far - near) / 0.24 m), 8 here
    # (each segment at most two 0.12 m height blocks long), the count that pays most.
    # Off by default: on an H100 it adds 5.3 ms to an 8192-env image, and 32 samples with
    # it match 40 without it in accuracy and time (benchmarks/RESULTS.md, 2026-12-23).
    march_segments: int = 0
    # Images rendered on an off-tick step for the envs that respawned on it (the wrapper),
    # so that a new episode's first observations show its new tile. 0: none; a respawned env
    # keeps its last episode's image until the next 20 Hz tick (up to 5 control steps), and
    # the off-tick steps cast no rays at all (issue 5's lever against the render's cost).
    respawn_budget: int = 64
    # The geom groups the camera sees of the robot, as a camera would: MuJoCo's renderer
    # shows groups 0-2 by default, and the model keeps its collision-only sole spheres in
    # group 3 (they stick out 5-10 mm past the visible foot boxes). Leaving them out also
    # cuts the robot's ray pass from 19 geoms to 11. () = the robot is not in the image.
    robot_groups: tuple[int, ...] = (0, 1, 2)

    @property
    def pixels(self) -> int:
        """Rays per image."""
        return self.width * self.height


@dataclass(frozen=True)
class CurriculumConfig:
    """The three-stage guided curriculum (curriculum.py); presets.py holds the ablations."""

    mode: str = "per_env"  # "per_env": levels per environment; "global": one set for all
    global_fraction: float = 0.5  # global mode: fraction of envs whose streak must be met
    successes_to_advance: int = 3  # consecutive path ends reached that advance a level
    stage1: bool = True  # terrain curriculum d_start -> max_difficulty (False: start at max)
    stage2: bool = True  # guide curriculum (False: no guide forces at all)
    stage3: bool = True  # perturbation curriculum (False: p stays at its initial magnitude)
    max_difficulty: int = 10  # d at which stage 1 ends
    guide_decay: float = 0.65  # f <- f * guide_decay per advance in stage 2
    # Below this f becomes 0 and stage 2 ends (the paper's 0.05; RESULTS.md has stairs at 0.01).
    guide_threshold: float = 0.05
    continuous_decay: float = 0.0  # >0: f <- f * this every episode in stage 2, success or not
    hold_guide: bool = False  # stage 2 keeps f at guide.initial_level (never decays, never ends)
    # Not in the paper (0 = off, its rule): in stage 2, this many consecutive failures undo
    # one decay (f <- min(f / guide_decay, guide.initial_level)). The guide alone carries a
    # zero-action robot down to f = 0.27 on flat d10 (benchmarks/guide_alone.py), so those
    # advances come free and an env can reach an f it never succeeds at; this steps back.
    guide_recover_after: int = 0
    # Not in the paper (0 = off, its rule): in stage 3 and after it (f = 0), this many
    # consecutive failures return the env to stage 2 at its last guide level (the smallest f
    # at or above guide_threshold), p kept; stage 3 resumes, at that p, when f falls through the
    # threshold again. The paper's stage 3 is one way: on stairs (CPU, RESULTS.md) every env
    # reached f = 0 on streaks at 10-39% success, then trained unguided at 4-25% for 6M steps.
    # With it and guide_recover_after at 3 the same run kept f near 0.07 and its unguided
    # policy walked 17.6% of d10 instead of 30.8% (RESULTS.md): an option to study, not a fix.
    guide_return_after: int = 0
    # Not in the paper (0 = off, its rule; per-env mode only): when a stage-2 episode ends,
    # an env whose guide level is more than this many decays above the median level of the
    # batch's stage-2 envs is set to that median (rounded to the higher guide), its streak
    # cleared. The paper trains one env, so its f is the policy's f; with one f per env, an
    # env can be left behind at f = 1 while the rest of the batch reaches f ~0.1, and the
    # policy, adapted to weak guidance, then never earns the streak that would let it out:
    # on gaps (CPU, RESULTS.md) one or two of 32 envs sat at f 1 through all of stage 2
    # (4.21M to 9.82M steps and on), where the policy reached no path end in 64 evaluation
    # trials. Freed (gap 2, two seeds), they did not make the policy walk farther there.
    guide_rejoin_gap: int = 0
    perturb_end: float = 1000.0  # N, p at the end of stage 3 (it starts at perturb.initial_magnitude)
    perturb_steps: int = 10  # linear advances from the initial magnitude to perturb_end


@dataclass(frozen=True)
class EnvConfig:
    """Everything `make_env` needs."""

    sim: SimConfig = field(default_factory=SimConfig)
    gait: GaitConfig = field(default_factory=GaitConfig)
    rewards: RewardWeights = field(default_factory=RewardWeights)
    guide: GuideConfig = field(default_factory=GuideConfig)
    perturb: PerturbConfig = field(default_factory=PerturbConfig)
    terrain: TerrainConfig = field(default_factory=TerrainConfig)
    termination: TerminationConfig = field(default_factory=TerminationConfig)
    curriculum: CurriculumConfig = field(default_factory=CurriculumConfig)
    depth: DepthConfig = field(default_factory=DepthConfig)
    path_obs: PathObsConfig = field(default_factory=PathObsConfig)
    # Not in the paper (False: its networks): an asymmetric critic. The value network reads
    # obs["privileged_state"], the policy's state with the env's curriculum levels appended
    # (curriculum.level_features: guide f, d / max_difficulty, p / perturb_end), which the
    # policy never sees. In stage 2 the envs hold different f, and f sets how far a walk
    # gets, so a critic blind to it mixes strongly and weakly guided returns in one value.
    # The levels reach the value MLP unnormalised (networks.py): f stays 1 through stage 1,
    # and a running std learnt from a constant would blow up its first cut.
    critic_levels: bool = False
    goal_speed: float = 1.0  # m/s along the path (goal reward and guide target)
    spawn_height: float = 0.0  # m above the nominal pose's sole-on-ground height at respawn
    # Each episode starts off its tile's spawn pose by U(-a, a) sideways (m) and in yaw (rad).
    # The paper's draft names "randomisation of the starting location of the robot" (a line
    # left commented out in its source). Without it, a deterministic policy without pushes
    # walks every evaluation trial of one terrain sample alike: 64 trials over 4 samples
    # were 4 walks (RESULTS.md). Small enough that the robot starts on every walkway.
    spawn_lateral: float = 0.05
    spawn_yaw: float = 0.1
    # What the base's height is measured from, for the observation, the base reward, the
    # guide's height target and the low-base fall: "walkway", the level the robot walks on
    # (terrain.py: gaps bridged, hurdle bars left out), or "terrain", the heightfield under
    # the base (the rule before the walkway existed: over a gap the guide pulled the base
    # towards the pit floor 1 m down; over a 38 cm bar it pushed the base up 38 cm, and a
    # base at its standing height (0.91 m) there was 0.53 m above the bar, under
    # termination.min_height, a fall; RESULTS.md, "The walkway level").
    height_from: str = "walkway"

    @property
    def episode_steps(self) -> int:
        """Control steps in the time limit."""
        return int(round(self.termination.time_limit * self.sim.control_hz))


@dataclass(frozen=True)
class CNNConfig:
    """The depth-image CNN of the policy and value networks (networks.py: Brax's VisionMLP,
    each convolution "SAME"-padded and followed by a ReLU; one entry per convolution).

    The default's multiply-adds per 48x48 image: 0.23M + 0.66M + 1.33M (the stride-1 third
    layer is 60% of them), in each of the two networks. `pool` is how the last feature map
    becomes the MLP's input: "avg" or "max" over the image (one number per channel: where
    a feature is is lost), "spatial_softmax" (its expected x, y per channel) or "none"
    (flattened: every position kept).
    """

    channels: tuple[int, ...] = (16, 32, 32)
    kernels: tuple[int, ...] = (5, 3, 3)
    strides: tuple[int, ...] = (2, 2, 1)
    pool: str = "avg"


@dataclass(frozen=True)
class PPOConfig:
    """Brax PPO hyperparameters (passed to brax.training.agents.ppo.train)."""

    num_envs: int = 4096
    num_timesteps: int = 100_000_000
    unroll_length: int = 20
    batch_size: int = 256
    num_minibatches: int = 32
    num_updates_per_batch: int = 4
    learning_rate: float = 3e-4
    # "none": Adam at learning_rate throughout. "adaptive_kl" (Brax's ADAPTIVE_KL, the rule
    # legged_gym's PPO uses): after each minibatch step the rate is divided by 1.5 when the
    # policy's KL from the one that collected the data exceeds 2 x desired_kl and multiplied
    # by 1.5 under half of it (kept in 1e-5..1e-2), starting from learning_rate.
    learning_rate_schedule: str = "none"
    desired_kl: float = 0.01
    entropy_cost: float = 1e-3
    discounting: float = 0.99
    gae_lambda: float = 0.95
    clipping_epsilon: float = 0.2
    reward_scaling: float = 1.0
    max_grad_norm: float = 1.0
    normalize_observations: bool = True  # running mean/std on obs["state"] (never on pixels)
    # Clip the normalised state to +-obs_clip before the networks (0 = off, Brax's default).
    # While the robot falls its velocities reach 20-30 running stds (RESULTS.md, the
    # adaptive-KL section), where a small weight change moves the output far.
    obs_clip: float = 0.0
    # Added in quadrature to every running std of the state normaliser (m, rad, ... as the
    # dimension's own unit): std = sqrt(var + floor^2), Brax's normalize_observations_std_eps
    # = floor^2. A dimension nearly constant while the normaliser learns it (the path
    # command's offsets while the guide holds the robot on the centreline) otherwise
    # turns millimetres into tens of stds later (RESULTS.md, the path command on the CPU).
    obs_std_floor: float = 0.0
    policy_hidden: tuple[int, ...] = (256, 256, 128)
    value_hidden: tuple[int, ...] = (256, 256, 128)
    activation: str = "swish"  # a name in brax.training.networks.ACTIVATION
    # Compute dtype of the networks' forward and backward passes (networks.NETWORK_DTYPES):
    # "bfloat16" is mixed precision (float32 parameters, optimiser and normaliser).
    network_dtype: str = "float32"
    # Multiplies the policy's Gaussian std (pre-tanh; Brax's NormalTanhDistribution
    # var_scale). At 1.0 (Brax's default) a fresh policy's std is softplus(0) = 0.69 before
    # the tanh: torque noise with a std of about half of every joint's limit. Deterministic
    # evaluation (the mean) does not see it.
    action_std_scale: float = 1.0
    cnn: CNNConfig = field(default_factory=CNNConfig)  # used when the depth camera is on


@dataclass(frozen=True)
class InitConfig:
    """Where a new run's networks start (train.py --init-from): fresh, or another run's
    checkpoint, to fine-tune it under a changed config (a curriculum rule, a reward weight)
    or to carry one terrain's policy to another. Brax PPO takes the parameters; Adam's
    moments and the step count start afresh, as for a new run. Used only when the run
    starts: a --resume continues from the run's own checkpoints."""

    # A run directory (its latest finished checkpoint), its checkpoints/ or one step's
    # directory; "" = freshly initialised networks.
    path: str = ""
    # Also start every env at the checkpoint's per-env curriculum levels (same terrain and
    # ppo.num_envs; streaks restart at 0). False: the config's initial levels.
    levels: bool = False
    # Take the checkpoint's value network too. False: a fresh one (for changed rewards,
    # whose returns the old critic would misjudge); the normaliser and policy are taken.
    value: bool = True


@dataclass(frozen=True)
class TrainConfig:
    """A training run: env + PPO + bookkeeping."""

    env: EnvConfig = field(default_factory=EnvConfig)
    ppo: PPOConfig = field(default_factory=PPOConfig)
    seed: int = 0
    num_evals: int = 20  # progress reports (and checkpoints) over the run, the first at step 0
    eval_trials: int = 128  # trials per periodic evaluation (eval.py defaults to 500)
    eval_difficulty: int = 10
    time_budget_s: float = 0.0  # s of wall-clock for this call (compile included); 0 = none
    # End the call at the first report whose periodic evaluation (guide off, eval_difficulty)
    # reaches this distance percentage (train.py --stop-at; the time-to-score benchmark).
    # 0 = none. Like time_budget_s it belongs to the call and may differ on every --resume.
    stop_at_pct: float = 0.0
    ablation: str = "full"  # the curriculum preset this run trains with (train.py --ablation)
    eval_variants: int = 16  # random terrain samples in the evaluation grid (trials spread over them)
    eval_time_limit: float = 0.0  # s per evaluation episode; 0 = from the longest evaluation path
    # Local accelerators to train on (train.py --devices; Brax PPO's max_devices_per_host):
    # the envs are split across them and the gradients averaged. 0 = every local device.
    devices: int = 0
    init: InitConfig = field(default_factory=InitConfig)  # the networks' starting point


# --------------------------------------------------------------------------------------
# Overrides and JSON round trip.


def _convert(value: str, typ: Any, key: str) -> Any:
    """Parse one override string into the field's type."""
    origin = typing.get_origin(typ)
    try:
        if typ is bool:
            low = value.lower()
            if low in ("1", "true", "yes", "on"):
                return True
            if low in ("0", "false", "no", "off"):
                return False
            raise ValueError
        if typ in (int, float, str):
            return typ(value)
        if origin is tuple:
            inner = typing.get_args(typ)[0]
            parts = [p for p in value.strip("()[] ").split(",") if p.strip()]
            return tuple(inner(p) for p in parts)
    except ValueError:
        pass
    raise ValueError(f"override {key}={value!r}: expected a value of type {_type_name(typ)}")


def _type_name(typ: Any) -> str:
    return getattr(typ, "__name__", str(typ))


def with_overrides(cfg: Any, overrides: list[str] | tuple[str, ...]) -> Any:
    """Apply dotted `key=value` overrides to a frozen dataclass tree (returns a new tree)."""
    for item in overrides:
        if "=" not in item:
            raise ValueError(f"override {item!r} is not of the form key=value (e.g. ppo.num_envs=64)")
        key, value = item.split("=", 1)
        cfg = _set_path(cfg, key.strip().split("."), value.strip(), key.strip())
    return cfg


def _set_path(node: Any, path: list[str], value: str, full_key: str) -> Any:
    hints = typing.get_type_hints(type(node))
    names = [f.name for f in dataclasses.fields(node)]
    head = path[0]
    if head not in names:
        raise ValueError(f"unknown config key {full_key!r}: {type(node).__name__} has {', '.join(names)}")
    current = getattr(node, head)
    if len(path) == 1:
        if dataclasses.is_dataclass(current):
            raise ValueError(f"config key {full_key!r} is a section; name one of its fields")
        return dataclasses.replace(node, **{head: _convert(value, hints[head], full_key)})
    if not dataclasses.is_dataclass(current):
        raise ValueError(f"config key {full_key!r}: {head!r} is not a section")
    return dataclasses.replace(node, **{head: _set_path(current, path[1:], value, full_key)})


def to_dict(cfg: Any) -> dict:
    """A JSON-ready dict of a config tree."""
    return dataclasses.asdict(cfg)


def changes(old: Any, new: Any) -> dict[str, list]:
    """{dotted key: [old value, new value]} for every leaf where two config trees differ."""
    def flat(tree: dict, prefix: str = "") -> dict[str, Any]:
        out: dict[str, Any] = {}
        for key, value in tree.items():
            if isinstance(value, dict):
                out.update(flat(value, f"{prefix}{key}."))
            else:
                out[f"{prefix}{key}"] = list(value) if isinstance(value, tuple) else value
        return out

    a = flat(old if isinstance(old, dict) else to_dict(old))
    b = flat(new if isinstance(new, dict) else to_dict(new))
    return {k: [a.get(k), b.get(k)] for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)}


# Keys added with a default that changes what a run does, each with the value that a config
# saved before the key existed ran with. A resumed run reads its missing keys as these, so it
# keeps its rules (training.load_config(..., legacy=True)); an evaluation reads them as
# today's defaults, so every policy is judged by one protocol.
LEGACY_DEFAULTS: dict[str, Any] = {
    "env.termination.leg_in_terrain": False,  # before 45dd9a7
    "env.termination.leg_depth": 0.0,  # before 55f1ece
    "env.spawn_lateral": 0.0,  # before 79fc2b7
    "env.spawn_yaw": 0.0,
    "env.height_from": "terrain",  # before the walkway level
}


def with_legacy_defaults(data: dict) -> dict:
    """A copy of a `to_dict` tree with each missing LEGACY_DEFAULTS key set to its old value."""
    import copy

    out = copy.deepcopy(data)
    for dotted, value in LEGACY_DEFAULTS.items():
        *sections, name = dotted.split(".")
        node = out
        for section in sections:
            node = node.setdefault(section, {})
        node.setdefault(name, value)
    return out


def from_dict(cls: type, data: dict) -> Any:
    """Rebuild a config tree of type `cls` from `to_dict` output (unknown keys are an error)."""
    hints = typing.get_type_hints(cls)
    kwargs = {}
    names = {f.name for f in dataclasses.fields(cls)}
    for key, value in data.items():
        if key not in names:
            raise ValueError(f"unknown config key {key!r} for {cls.__name__}")
        typ = hints[key]
        if dataclasses.is_dataclass(typ):
            kwargs[key] = from_dict(typ, value)
        elif typing.get_origin(typ) is tuple:
            kwargs[key] = tuple(value)
        else:
            kwargs[key] = value
    return cls(**kwargs)


def save_json(cfg: Any, path: str) -> None:
    """Write a config tree as JSON."""
    with open(path, "w") as f:
        json.dump(to_dict(cfg), f, indent=2, sort_keys=True)


def load_json(cls: type, path: str) -> Any:
    """Read a config tree of type `cls` from JSON."""
    with open(path) as f:
        return from_dict(cls, json.load(f))
