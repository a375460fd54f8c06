"""Typed experiment configuration: the Hydra schema, every default in its dataclasses.

The dataclasses below are registered with Hydra's ConfigStore as the schema of
`configs/config.yaml`, so a misspelt key or a value of the wrong type fails at start-up with
Hydra's own message. Each field's default and the comment beside it are the one statement of
that setting (docs/configuration.md is rendered from them). The entry point converts the
composed DictConfig once (`settings.validation.from_dictconfig`) into these objects and checks
them; nothing writes back into them afterwards.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any


@dataclass
class AirfoilConfig:
    """The state: which NACA 4-digit parameters are state variables, their box (Tables II-III),
    and the fixed values of the others."""

    # State variables, any of thickness, camber, camber_position, alpha_deg (Table II).
    axes: list[str] = field(default_factory=lambda: ["thickness", "camber"])
    lower: list[float] = field(default_factory=lambda: [10.0, 0.0])  # Table III: t 10 %, m 0 %
    upper: list[float] = field(default_factory=lambda: [18.0, 5.0])  # Table III: t 18 %, m 5 %
    thickness: float = 12.0  # % chord, used when thickness is not a state variable
    camber: float = 2.0  # % chord, used when camber is not a state variable
    camber_position: float = 0.4  # location of max camber (x/c), fixed in the paper (NACA x4xx)
    alpha_deg: float = 0.0  # angle of attack in degrees, fixed in the paper

    def fixed_values(self) -> dict[str, float]:
        """The NACA 4-digit parameters that are not state axes, at their fixed values."""
        values = {"thickness": self.thickness, "camber": self.camber,
                  "camber_position": self.camber_position, "alpha_deg": self.alpha_deg}
        return {name: v for name, v in values.items() if name not in self.axes}


@dataclass
class PlantConfig:
    """What the hierarchy morphs (`multires_q.plants`, docs/plants.md): `plant=panel` (the
    default), `plant=neuralfoil` or `plant=function`."""

    # panel (NACA sections by the inviscid panel method: c_l, c_m), neuralfoil (viscous c_l,
    # c_d, c_m; pip install -e '.[viscous]'), or function (any function or Plant).
    kind: str = "panel"
    reynolds: float = 1.0e6  # neuralfoil: chord Reynolds number
    mach: float = 0.0  # neuralfoil: free-stream Mach number
    model_size: str = "large"  # neuralfoil: network size (xxsmall ... xxxlarge)
    # function: the dotted path 'package.module.name' of a Plant or of fn(points[K, N]) ->
    # [K, n_outputs], resolved as Hydra resolves `_target_`.
    target: str | None = None
    outputs: list[str] = field(default_factory=lambda: ["y"])  # function: a function's outputs
    fixed: dict[str, float] = field(default_factory=dict)  # function: a Plant's non-state axes


@dataclass
class PanelConfig:
    """The panel method behind every c_l table (docs/aerodynamics.md) and the table cache."""

    # null = Richardson extrapolation of 64 and 128 panels (6.6e-4 from converged); an even
    # int = a plain solve; [N1, N2] = Richardson of those counts.
    n_panels: Any = None
    cache_dir: str = ".cache/panel"  # tables, keyed by the exact points and every setting
    use_cache: bool = True  # false = solve every table again
    # Big tables (>= 1,024 shapes per p) from a verified Chebyshev fit in (t, m) of about 113
    # direct solves (`aero.fit`); false = every vertex solved directly.
    fit: bool = True
    # The fit must match direct solves at 32 held-out vertices within this |c_l| (any alpha).
    fit_tol: float = 1.0e-9


@dataclass
class DiscretizationConfig:
    """The levels (Table I, Eqs. 2-11): coarsest spacing, refinement factor g_f, levels M, and
    the region each finer level covers."""

    h: list[float] = field(default_factory=lambda: [0.5, 0.5])  # coarsest spacing h^1 per axis
    g_f: float = 0.2  # refinement factor in (0, 1): h^(j+1) = g_f h^j
    M: int = 3  # number of levels
    # The next level's region: the bounding box of the pseudo-goals +- one step (box), or the
    # band around them (band).
    rule: str = "box"
    # One +-band per level; null = delta^j = goal.band g_f^(j-1) (0.05, 0.01, 0.002).
    bands: list[float] | None = None
    # What ranks the pseudo-goals for a capped region (`discretization.area`): constant,
    # moment (|c_m|), shape_distance, or an output of the plant such as c_d.
    area_cost: str = "constant"
    # Most states of a refined level (>= one patch); null = no cap, the rule above unchanged.
    area_cap: int | None = None
    area_reference: list[float] | None = None  # shape_distance's reference, one per state axis
    # With a cap, the finest level's goals chosen the same way, as if for one more level: the
    # hierarchy ends at the cost's minimum over the goal set, not anywhere on it.
    area_final: bool = False


@dataclass
class GoalConfig:
    """The goal of Section VI: the target lift coefficient g (Eq. 13) and the first band."""

    value: float = 0.2  # target g of Eq. 13
    band: float = 0.05  # delta^1: level-1 pseudo-goals are vertices with |c_l - g| <= band
    output: str = "c_l"  # the plant output the goal is on (c_l, c_d, c_m or a function's)


@dataclass
class EnvConfig:
    """Episode rules shared by learning and evaluation."""

    # Reward of a step out of the region (Eq. 13 gives 0 when the state stays); terminal.
    boundary_penalty: float = 0.0
    # Step cap = factor x the grid's diameter in steps; reaching it truncates (the paper's
    # "lost" agent).
    step_cap_factor: float = 3.0
    # Added to the reward of a step onto a pseudo-goal; 0 = Eq. 13 alone (the paper's). null:
    # 1.0 with a capped area of interest (discretization.area_cap), where it draws each level's
    # agent along the goal set into its patch, else 0 (`settings.adapter.goal_reward`).
    goal_reward: float | None = None


@dataclass
class AgentConfig:
    """The learner of Section VI: tabular Q-learning (Eq. 1) with epsilon-greedy behaviour."""

    episodes_per_level: int = 5000  # episodes of Q-learning per level (Sec. VI)
    record_every: int = 200  # episodes between recorded Q tables (Fig. 6)
    learning_rate: float = 0.5  # alpha of Eq. 1
    gamma: float = 0.9  # discount of Eq. 1
    eps_start: float = 1.0  # epsilon, linear from eps_start over each level's episodes ...
    eps_end: float = 0.05  # ... to eps_end (optax.linear_schedule)
    # true = a level starts from the coarser level's Q at the nearest vertices.
    init_from_coarser: bool = False
    # Every Q(s, a) of a fresh table (the baseline's too). Not 0: with the default boundary
    # penalty of 0 a step out of the region is learned as exactly 0, so a zero table cannot
    # tell "stepped out here" from "never tried" and random tie-breaking keeps choosing the
    # exit. Any positive value far below the per-step rewards removes that tie
    # (docs/method.md, "Initial Q"); 0 is the literal zero table.
    q_init: float = 1e-7
    q_dtype: str = "float32"  # dtype of the Q tables: float32 or float64
    # Levels with more states keep only their final Q: every snapshot is still evaluated, but
    # R x seeds x S x A snapshots of a multi-million-state level would not fit in memory.
    snapshot_max_states: int = 250_000
    # The TD target (`learning.td`): q_learning (Eq. 1, the paper's), sarsa, expected_sarsa or
    # double_q; every other setting means the same for all four (docs/method.md, "Learners").
    algorithm: str = "q_learning"
    # The last eps_hold_episodes of each level keep epsilon at eps_end (the evaluation's 5 %
    # by default): epsilon anneals over the episodes before them. 0 = the paper's schedule.
    eps_hold_episodes: int = 0


@dataclass
class EvaluationConfig:
    """The Monte Carlo test of Section VI-B, of every recorded Q table (Fig. 6)."""

    runs: int = 500  # runs per recorded Q table
    # "The agent retains a 5% probability of choosing a random action" (uniform over all 2N).
    random_action_prob: float = 0.05
    # Runs of the same test on the optimal policy (Q* by value iteration) of every level and of
    # the composite agent: the ceiling the learned tables are measured against. 0 skips it.
    ceiling_runs: int = 10_000
    # true = the cost output (discretization.area_cost) at the shapes the composite agent ends
    # at, against its brute-force minimum over the goal set (`experiment.optimum`).
    optimum: bool = False
    optimum_h: list[float] | None = None  # that brute force's lattice per axis; null = h^M


@dataclass
class BaselineConfig:
    """The single-resolution baseline the paper only argues about: the finest spacing over the
    whole domain, trained by the same learner."""

    enabled: bool = True  # train it (false: report its state count only)
    episodes: int | None = None  # null = M x agent.episodes_per_level, the levels' total budget
    save_snapshots: bool = False  # keep its snapshots in q_tables.npz (R x 100,651 x 4 a seed)
    max_states: int = 250_000  # larger single-resolution grids are counted, not trained
    # Parallel episodes of its learner; null = num_envs, the levels' setting. The fast setting
    # of earlier runs is num_envs=64 with eps_decay_episodes=15000 (docs/method.md, "Baseline").
    num_envs: int | None = None
    # Epsilon anneals over this many episodes, then stays at eps_end; null =
    # agent.episodes_per_level, as on a level.
    eps_decay_episodes: int | None = None
    # Train it on a second thread beside the levels (the numbers are the same either way).
    concurrent: bool = True


@dataclass
class LimitsConfig:
    """Size limits checked before any panel solve or table allocation (`settings.limits`): a run
    over one stops with one line naming the level, its spacing, states, memory and the
    override."""

    # States of one level (or of the trained baseline). Exact where the region is known, else
    # Eqs. 2-11 over the parent's box. 20M states are about 6 h of panel solves on two cores.
    max_states_per_level: int = 20_000_000
    max_memory_gib: float | None = None  # null = memory_fraction x the memory available at start
    memory_fraction: float = 0.75  # of MemAvailable (/proc/meminfo) when max_memory_gib is null


@dataclass
class ContinuousTaskConfig:
    """The continuous-shape task a function approximator learns (`continuous_airfoil`).

    The same goal, final band delta^M, step-cap rule and Monte Carlo test as the hierarchy's;
    these settings choose the step, the c_l source and the starts.
    """

    spacing: list[float] | None = None  # step per axis; null = the finest level's h^M
    # table (the plant's table, interpolated) or solver (the panel method at every step).
    cl_source: str = "table"
    # The table's lattice per axis; null = the finest level's h^M. A coarser lattice read with
    # cl_interpolation=cubic serves where h^M's lattice is too big (4-D: 7.7e8 vertices).
    table_spacing: list[float] | None = None
    cl_interpolation: str = "linear"  # linear (multilinear) or cubic (4^N stencil)
    # Starts: the non-goal lattice points (the single-resolution grid's starts), or uniform
    # over the box.
    start: str = "lattice"


@dataclass
class TuningConfig:
    """A learner's tuning sweep: every combination of its grids, trained on the tuning seeds (not
    the reported ones) and ranked by its mean success over snapshots. No run reads it."""

    # The tuning seeds, disjoint from the reported ones (seed ... seed + num_seeds - 1).
    seeds: list[int] = field(default_factory=lambda: [100, 101, 102])
    runs: int = 200  # Monte Carlo runs per snapshot while tuning


@dataclass
class DQNTuningConfig(TuningConfig):
    """The DQN's sweep (`experiments/benchmark.py dqn`): each grid holds the values tried of the
    `dqn` setting of its name; hidden and train_every are one compile each, the other grids are
    vmapped inside it."""

    # Adam step sizes tried (dqn.learning_rate).
    learning_rate: list[float] = field(default_factory=lambda: [3e-4, 1e-3, 3e-3])
    reward_scale: list[float] = field(default_factory=lambda: [10.0, 100.0])  # dqn.reward_scale
    gamma: list[float] = field(default_factory=lambda: [0.9, 0.99])  # discounts (dqn.gamma)
    # MLP widths tried (dqn.hidden).
    hidden: list[list[int]] = field(default_factory=lambda: [[64, 64], [128, 128]])
    train_every: list[int] = field(default_factory=lambda: [1, 2])  # dqn.train_every


@dataclass
class PPOTuningConfig(TuningConfig):
    """PPO's sweep (`experiments/benchmark.py function_approximation`): each grid holds the
    values tried of the `ppo` setting of its name; hidden is one compile each, the other grids
    are vmapped inside it."""

    # Adam step sizes tried (ppo.learning_rate).
    learning_rate: list[float] = field(default_factory=lambda: [2.5e-4, 1e-3])
    ent_coef: list[float] = field(default_factory=lambda: [0.0, 0.01])  # entropy bonuses
    gamma: list[float] = field(default_factory=lambda: [0.99])  # discounts (ppo.gamma)
    hidden: list[list[int]] = field(default_factory=lambda: [[64, 64]])  # MLP widths (ppo.hidden)


@dataclass
class DQNConfig(ContinuousTaskConfig):
    """DQN on the continuous-shape environment (`multires_q.agents.dqn`; `learner=dqn`).

    The budget is the multiresolution agent's: about 163,000 transitions per learner in the
    default run (3 levels x 5,000 episodes). The other defaults are the best of its sweep,
    `dqn.tuning` (benchmarks/dqn.json; docs/results.md, "DQN baseline").
    """

    total_steps: int = 160_000  # environment transitions per seed
    chunks: int = 20  # network snapshots tested by Monte Carlo (the learning curve)
    num_envs: int = 16  # environments stepped side by side
    buffer_size: int = 50_000  # replay buffer transitions
    batch_size: int = 64  # transitions per gradient step
    learning_starts: int = 1000  # transitions before the first gradient step
    train_every: int = 1  # vectorised env steps per gradient step
    target_every: int = 100  # vectorised env steps per target-network update
    hidden: list[int] = field(default_factory=lambda: [64, 64])  # MLP widths
    learning_rate: float = 1e-3  # Adam
    gamma: float = 0.9  # as the tabular agents' (agent.gamma)
    eps_start: float = 1.0  # epsilon-greedy exploration, linear from eps_start ...
    eps_end: float = 0.05  # ... to eps_end over eps_decay_fraction of the steps
    eps_decay_fraction: float = 0.5  # epsilon anneals over this fraction of total_steps
    tau: float = 1.0  # target = tau online + (1 - tau) target at each update; 1 = a hard copy
    reward_scale: float = 100.0  # multiplies the rewards: Eq. 13's are ~1e-3 per step
    tuning: DQNTuningConfig = field(default_factory=DQNTuningConfig)  # the sweep behind these


@dataclass
class PPOConfig(ContinuousTaskConfig):
    """PPO on the continuous-shape environment (`multires_q.agents.ppo`; `learner=ppo`).

    Defaults are PureJaxRL's PPO settings; the N-D experiments set the tuned ones
    (benchmarks/function_approximation.json).
    """

    total_steps: int = 1_024_000  # environment transitions per seed
    chunks: int = 20  # policy snapshots tested by Monte Carlo (the learning curve)
    num_envs: int = 16  # environments stepped side by side
    num_steps: int = 128  # rollout length per environment between updates
    update_epochs: int = 4  # passes over each rollout
    num_minibatches: int = 4  # minibatches per pass
    hidden: list[int] = field(default_factory=lambda: [64, 64])  # MLP widths (policy and value)
    learning_rate: float = 2.5e-4  # Adam
    anneal_lr: bool = True  # the learning rate falls linearly to 0 over the updates
    gamma: float = 0.99  # discount
    gae_lambda: float = 0.95  # lambda of generalised advantage estimation
    clip_eps: float = 0.2  # surrogate and value clip range
    ent_coef: float = 0.01  # entropy bonus
    vf_coef: float = 0.5  # weight of the value loss
    max_grad_norm: float = 0.5  # global gradient-norm clip
    reward_scale: float = 100.0  # multiplies the rewards: Eq. 13's are ~1e-3 per step
    tuning: PPOTuningConfig = field(default_factory=PPOTuningConfig)  # the sweep behind these


@dataclass
class OperationalConfig:
    """The operational stage (docs/operational.md): the learned composite agent flown in time
    through morphing dynamics.

    Per-variable lists hold one value (every state variable) or one per `airfoil.axes` entry.
    The actuator constants are chosen, not taken from a measured actuator; units are seconds
    and state units (% chord) per second.
    """

    enabled: bool = True  # fly the composite agent after learning (summary.json "operational")
    starts: int = 200  # flights per seed, from the Monte Carlo's level-1 start vertices
    # lag: dx/dt = clip((x_cmd - x) / tau, -r_max, r_max) (first order, rate-saturated); or
    # second_order.
    actuator: str = "lag"
    tau_s: list[float] = field(default_factory=lambda: [0.2])  # lag time constant
    rate_max: list[float] = field(default_factory=lambda: [1.0])  # largest |dx/dt|, % chord/s
    omega: list[float] = field(default_factory=lambda: [10.0])  # second_order, rad/s
    zeta: list[float] = field(default_factory=lambda: [0.7])  # second_order damping ratio
    dt_s: float = 0.02  # fixed RK4 step (tau / 10)
    horizon_s: float = 40.0  # flight length; a goal sequence's dwell per goal when dwell_s is null
    # The next decision on arrival within arrival_tol of the command (arrival), or every
    # decision_interval_s (interval).
    decision: str = "arrival"
    arrival_tol: float = 0.05  # in spacings of the commanded level, every variable
    decision_interval_s: float = 1.0  # decision=interval: seconds between decisions
    # The last k distinct commands may not be commanded again, so the command never cycles in
    # k + 1 or fewer moves (1: no A -> B -> A); 0 = off.
    tabu: int = 0
    record_every: int = 5  # RK4 steps per history sample (the metrics' time resolution)
    cl_check_points: int = 200  # trajectory samples where the panel solver checks the table c_l
    cl_tolerance: float = 1.0e-4  # largest accepted |table - panel| there (5 % of +-0.002)
    # c_l along the flights: linear (2^N corners) or cubic (4^N stencil, O(h^4); the N-D
    # setting, where coarse cells are wide).
    cl_interpolation: str = "linear"
    plot_runs: int = 4  # flights drawn in operational.png's small multiples
    # A goal sequence: lift requirements flown one after the other (experiment=paper_sequence);
    # null = one goal, goal.value.
    goals: list[float] | None = None
    dwell_s: list[float] | None = None  # seconds per goal of the sequence; null = horizon_s each


@dataclass
class TrackerConfig:
    """Where a finished run's numbers also go (`multires_q.reporting.tracker`); never a result.

    `tracker=mlflow` logs each job as an MLflow run: by default into a SQLite file, the sweep
    directory's `mlflow.db` for a multirun and `outputs/mlflow.db` (under the launch directory)
    for a single run. `tracker=tensorboard` writes event files into `<run dir>/tensorboard/`.
    """

    kind: str = "none"  # none, mlflow or tensorboard
    uri: str | None = None  # mlflow: a tracking URI; null = SQLite in the sweep dir or outputs/
    experiment: str | None = None  # mlflow: the experiment's name; null = the config's `name`


@dataclass
class Config:
    """The run: the groups above, and these settings of the job itself."""

    airfoil: AirfoilConfig = field(default_factory=AirfoilConfig)
    plant: PlantConfig = field(default_factory=PlantConfig)
    panel: PanelConfig = field(default_factory=PanelConfig)
    discretization: DiscretizationConfig = field(default_factory=DiscretizationConfig)
    goal: GoalConfig = field(default_factory=GoalConfig)
    env: EnvConfig = field(default_factory=EnvConfig)
    agent: AgentConfig = field(default_factory=AgentConfig)
    evaluation: EvaluationConfig = field(default_factory=EvaluationConfig)
    baseline: BaselineConfig = field(default_factory=BaselineConfig)
    limits: LimitsConfig = field(default_factory=LimitsConfig)
    dqn: DQNConfig = field(default_factory=DQNConfig)
    ppo: PPOConfig = field(default_factory=PPOConfig)
    operational: OperationalConfig = field(default_factory=OperationalConfig)
    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    name: str = "paper"  # the run directory is `outputs/<name>/<date>/`
    # What the job trains (`experiment.cli.PIPELINES`): hierarchy (the paper's levels, with the
    # single-resolution baseline beside them), single_resolution (the baseline alone), dqn, ppo.
    learner: str = "hierarchy"
    seed: int = 0  # seeds seed ... seed + num_seeds - 1, vmapped in one job
    num_seeds: int = 5  # seeds per job, learned side by side (vmapped)
    # Parallel episodes per learner: 1 = the paper's sequential algorithm, exactly; above
    # agent.record_every, episodes carry over snapshots (docs/method.md, "Parallel episodes").
    num_envs: int = 1
    # Progress bars: per level, per c_l table once it runs over 3 s, the ceiling; false keeps
    # one log line per table.
    progress: bool = True
    figures: bool = True  # false = no figures (summary.json, tables, Q tables and CSVs only)
    resume: str | None = None  # a run directory to continue
    compile_cache_dir: str | None = ".cache/jax"  # persistent XLA cache; null disables it


def register_configs() -> None:
    """Register the schema with Hydra's ConfigStore as `base_config`."""
    from hydra.core.config_store import ConfigStore

    ConfigStore.instance().store(name="base_config", node=Config)


def to_dict(cfg: Config) -> dict:
    """Plain-dict view of the config (for summaries and checkpoints)."""
    return asdict(cfg)
