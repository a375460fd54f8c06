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
    """Which airfoil parameters are state variables, their box, and the fixed values of the rest."""

    axes: list[str] = field(default_factory=lambda: ["thickness", "camber"])
    lower: list[float] = field(default_factory=lambda: [10.0, 0.0])  # Table III
    upper: list[float] = field(default_factory=lambda: [18.0, 5.0])
    thickness: float = 12.0  # % chord, used when thickness is not an axis
    camber: float = 2.0  # % chord
    camber_position: float = 0.4  # fraction of chord
    alpha_deg: float = 0.0

    def fixed_values(self) -> dict[str, float]:
        """The NACA 4-digit parameters that are not state axes, at their fixed values."""
        values = {"thickness": self.thickness, "camber": self.camber,
                  "camber_position": self.camber_position, "alpha_deg": self.alpha_deg}
        return {name: v for name, v in values.items() if name not in self.axes}


@dataclass
class PanelConfig:
    """Panel-method settings (None = the solver's accurate default) and the table cache."""

    n_panels: Any = None  # null: Richardson of 64, 128; an even int; or a pair [N1, N2]
    cache_dir: str = ".cache/panel"
    use_cache: bool = True
    # Big tables from a verified Chebyshev fit in (t, m) of a few direct solves
    # (multires_q.aero.fit); false = every vertex solved directly.
    fit: bool = True
    fit_tol: float = 1.0e-9  # the fit's verified bound on |c_l - direct c_l|


@dataclass
class PlantConfig:
    """What the hierarchy morphs (`multires_q.plants`): the panel method, NeuralFoil, a function."""

    kind: str = "panel"  # panel (inviscid c_l, c_m), neuralfoil (viscous c_l, c_d, c_m), function
    reynolds: float = 1.0e6  # neuralfoil: chord Reynolds number
    mach: float = 0.0  # neuralfoil: free-stream Mach number
    model_size: str = "large"  # neuralfoil: its network size
    target: str | None = None  # function: 'package.module.name', resolved as Hydra's _target_
    outputs: list[str] = field(default_factory=lambda: ["y"])  # function: its output names
    fixed: dict[str, float] = field(default_factory=dict)  # function: values of non-state axes


@dataclass
class DiscretizationConfig:
    """The paper's Table I: coarsest spacing per axis, refinement factor g_f, number of levels M."""

    h: list[float] = field(default_factory=lambda: [0.5, 0.5])
    g_f: float = 0.2
    M: int = 3
    rule: str = "box"  # refinement region rule: "box" or "band"
    bands: list[float] | None = None  # +-band per level (length M); None: goal.band*g_f^(j-1)
    # The cost-chosen area of interest (area.choose_area); area_cap None is today's rule.
    # ranks pseudo-goals: constant, moment (|c_m|), shape_distance, or a plant output (c_d)
    area_cost: str = "constant"
    area_cap: int | None = None  # most states of a refined level; None: no cap
    area_reference: list[float] | None = None  # shape_distance's reference, one per state axis
    # With a cap, the finest level's goals chosen the same way (as if for one more level): the
    # hierarchy ends at the cost's minimum over the goal set, not anywhere on it.
    area_final: bool = False


@dataclass
class GoalConfig:
    """Target lift coefficient g (Eq. 13) and the initial +-band of the pseudo-goals."""

    value: float = 0.2
    band: float = 0.05
    output: str = "c_l"  # the plant output the goal is on


@dataclass
class EnvConfig:
    """Episode rules shared by learning and evaluation."""

    boundary_penalty: float = 0.0  # added to the (zero) Eq. 13 reward of a step out of the region
    step_cap_factor: float = 3.0  # step cap = factor x grid diameter in steps (truncation)
    # Added to the reward of a step onto a pseudo-goal; 0 = Eq. 13 alone (the paper's). null:
    # 1.0 with a capped area of interest (discretization.area_cap), where it draws each level's
    # agent along the goal set into its patch, else 0 (`settings.adapter.goal_reward`).
    goal_reward: float | None = None


@dataclass
class AgentConfig:
    """Tabular Q-learning (Eq. 1) with epsilon-greedy behaviour."""

    episodes_per_level: int = 5000
    record_every: int = 200
    learning_rate: float = 0.5
    gamma: float = 0.9
    eps_start: float = 1.0
    eps_end: float = 0.05
    init_from_coarser: bool = False
    # Initial value of every Q(s, a) of a fresh table (the baseline's too). Not 0: with the
    # default boundary penalty of 0 a step out of the region is learned as exactly 0, so a
    # zero table cannot tell "stepped out here" from "never tried" and random tie-breaking
    # keeps choosing the exit. Any positive value far below the per-step rewards removes
    # that tie (README, "Initial Q"); 0 is the literal zero table.
    q_init: float = 1e-7
    q_dtype: str = "float32"
    # Levels with more states keep only their final Q: every snapshot is still evaluated, but
    # R x seeds x S x A snapshots of a multi-million-state level would not fit in memory.
    snapshot_max_states: int = 250_000
    # The TD target (multires_q.learning.td): q_learning (Eq. 1, the paper's), sarsa, expected_sarsa
    # or double_q; every other setting means the same for all four (README, "Learners").
    algorithm: str = "q_learning"
    # The last eps_hold_episodes of each level keep epsilon at eps_end (the evaluation's 5 %
    # by default): epsilon anneals over the episodes before them. 0 = the paper's schedule.
    eps_hold_episodes: int = 0


@dataclass
class EvaluationConfig:
    """Monte Carlo evaluation of recorded Q tables (the paper's Fig. 6)."""

    runs: int = 500
    random_action_prob: float = 0.05
    # Monte Carlo runs of the optimal policy (Q* by value iteration) of every level and of the
    # composite agent: the ceiling the learned tables are measured against. 0 disables it.
    ceiling_runs: int = 10_000
    # The cost output (discretization.area_cost) at the shapes the composite agent ends at,
    # against its brute-force minimum over the goal set (`experiment.optimum`).
    optimum: bool = False
    optimum_h: list[float] | None = None  # its lattice spacing per axis; None: h^M


@dataclass
class BaselineConfig:
    """Single-resolution baseline: the finest spacing over the whole domain."""

    enabled: bool = True
    episodes: int | None = None  # None = M x agent.episodes_per_level (same total budget)
    save_snapshots: bool = False  # its snapshots are large (R x 100,651 x 4)
    max_states: int = 250_000  # larger single-resolution grids are counted, not trained
    # The same learner as the levels by default: their num_envs, and epsilon annealed over
    # agent.episodes_per_level episodes like each level's (then held at eps_end). The fast
    # setting of earlier runs is num_envs=64 eps_decay_episodes=15000 (README, "Baseline").
    num_envs: int | None = None  # None = num_envs
    eps_decay_episodes: int | None = None  # None = agent.episodes_per_level
    # Train it on a second thread beside the levels (numbers are identical either way).
    concurrent: bool = True


@dataclass
class LimitsConfig:
    """Size limits checked before any panel solve or table allocation (`limits`)."""

    # States of one level (or of the trained baseline). Exact where the region is known, else
    # Eqs. 2-11 over the parent's box. 20M states are about 6 h of panel solves on two cores.
    max_states_per_level: int = 20_000_000
    max_memory_gib: float | None = None  # None = memory_fraction x available memory at start
    memory_fraction: float = 0.75  # of MemAvailable (/proc/meminfo) when max_memory_gib is None


@dataclass
class ContinuousTaskConfig:
    """The continuous-shape task a function approximator learns (`continuous_airfoil`).

    The same goal, final band delta^M, step-cap rule and Monte Carlo test as the hierarchy's;
    these settings choose the step, the c_l source and the starts.
    """

    spacing: list[float] | None = None  # step per axis; null = the finest level's h^M
    cl_source: str = "table"  # "table" (the plant's table, interpolated) or "solver"
    # The table's lattice per axis; null = the finest level's h^M. A coarser lattice read with
    # cl_interpolation=cubic serves where h^M's lattice is too big (4-D: 7.7e8 vertices).
    table_spacing: list[float] | None = None
    cl_interpolation: str = "linear"  # "linear" (multilinear) or "cubic" (4^N stencil)
    start: str = "lattice"  # starts: non-goal lattice points, or "uniform" over the box


@dataclass
class DQNConfig(ContinuousTaskConfig):
    """DQN on the continuous-shape environment (`multires_q.agents.dqn`; `learner=dqn`).

    The budget is the multiresolution agent's: about 163,000 transitions per learner in the
    default run (3 levels x 5,000 episodes). Defaults: the best of the sweep below.
    """

    total_steps: int = 160_000  # environment transitions per seed
    chunks: int = 20  # snapshots tested by Monte Carlo (the learning curve)
    num_envs: int = 16
    buffer_size: int = 50_000
    batch_size: int = 64
    learning_starts: int = 1000
    train_every: int = 1  # vectorised env steps per gradient step
    target_every: int = 100  # vectorised env steps per target update
    hidden: list[int] = field(default_factory=lambda: [64, 64])
    learning_rate: float = 1e-3
    gamma: float = 0.9
    eps_start: float = 1.0
    eps_end: float = 0.05
    eps_decay_fraction: float = 0.5  # epsilon anneals over this fraction of total_steps
    tau: float = 1.0  # 1 = hard target copy
    reward_scale: float = 100.0  # Eq. 13 rewards are ~1e-3 per step
    # The tuning sweep (`experiments/benchmark.py dqn`): every combination below is trained on
    # the tuning seeds (not the reported ones) and ranked by its mean success over snapshots.
    sweep_seeds: list[int] = field(default_factory=lambda: [100, 101, 102])
    sweep_runs: int = 200  # Monte Carlo runs per snapshot while tuning
    sweep_learning_rate: list[float] = field(default_factory=lambda: [3e-4, 1e-3, 3e-3])
    sweep_reward_scale: list[float] = field(default_factory=lambda: [10.0, 100.0])
    sweep_gamma: list[float] = field(default_factory=lambda: [0.9, 0.99])
    sweep_hidden: list[list[int]] = field(default_factory=lambda: [[64, 64], [128, 128]])
    sweep_train_every: list[int] = field(default_factory=lambda: [1, 2])


@dataclass
class PPOConfig(ContinuousTaskConfig):
    """PPO on the continuous-shape environment (`multires_q.agents.ppo`; `learner=ppo`).

    Defaults are PureJaxRL's PPO settings; the N-D experiments set the tuned ones.
    """

    total_steps: int = 1_024_000  # environment transitions per seed
    chunks: int = 20  # snapshots tested by Monte Carlo (the learning curve)
    num_envs: int = 16
    num_steps: int = 128  # rollout length per environment between updates
    update_epochs: int = 4
    num_minibatches: int = 4
    hidden: list[int] = field(default_factory=lambda: [64, 64])
    learning_rate: float = 2.5e-4
    anneal_lr: bool = True
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_eps: float = 0.2
    ent_coef: float = 0.01
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    reward_scale: float = 100.0  # Eq. 13 rewards are ~1e-3 per step
    # The tuning sweep (`experiments/benchmark.py function_approximation`): every combination
    # below on the tuning seeds (not the reported ones), ranked by mean success over snapshots.
    sweep_seeds: list[int] = field(default_factory=lambda: [100, 101, 102])
    sweep_runs: int = 200
    sweep_learning_rate: list[float] = field(default_factory=lambda: [2.5e-4, 1e-3])
    sweep_ent_coef: list[float] = field(default_factory=lambda: [0.0, 0.01])
    sweep_gamma: list[float] = field(default_factory=lambda: [0.99])
    sweep_hidden: list[list[int]] = field(default_factory=lambda: [[64, 64]])


@dataclass
class OperationalConfig:
    """The operational stage: the composite policy flown in time through the morphing dynamics.

    Per-variable lists hold one value (every state variable) or one per `airfoil.axes` entry.
    The actuator constants are chosen, not taken from a measured actuator (README,
    "Operational stage"); units: seconds and state units (% chord) per second.
    """

    enabled: bool = True  # fly the default run's composite agent after learning
    starts: int = 200  # flights per seed (5 seeds: 1,000 flights)
    actuator: str = "lag"  # "lag" (first order, rate-saturated) or "second_order"
    tau_s: list[float] = field(default_factory=lambda: [0.2])  # lag time constant
    rate_max: list[float] = field(default_factory=lambda: [1.0])  # |dx/dt| limit, % chord/s
    omega: list[float] = field(default_factory=lambda: [10.0])  # second_order, rad/s
    zeta: list[float] = field(default_factory=lambda: [0.7])  # second_order damping ratio
    dt_s: float = 0.02  # RK4 step (tau / 10)
    horizon_s: float = 40.0  # flight length (each segment's dwell in a goal sequence)
    decision: str = "arrival"  # "arrival" (within arrival_tol of the command) or "interval"
    arrival_tol: float = 0.05  # spacings of the commanded level, per variable
    decision_interval_s: float = 1.0  # decision="interval": seconds between decisions
    tabu: int = 0  # the last `tabu` distinct commands may not be commanded again (0: off)
    record_every: int = 5  # RK4 steps between history samples (metrics' time resolution)
    cl_check_points: int = 200  # trajectory samples checked against the panel solver
    cl_tolerance: float = 1.0e-4  # largest |table - panel| c_l accepted at those samples
    cl_interpolation: str = "linear"  # c_l along the flights: "linear" or "cubic" (4^N stencil)
    plot_runs: int = 4  # flights drawn in the figure's small multiples
    goals: list[float] | None = None  # a goal sequence (experiment=paper_sequence); None: off
    dwell_s: list[float] | None = None  # seconds per goal; None: horizon_s each


@dataclass
class TrackerConfig:
    """Where a finished run's numbers also go (`multires_q.reporting.tracker`); never a result.

    `tracker=mlflow` logs each job as an MLflow run: by default into a SQLite file, the sweep
    directory's `mlflow.db` for a multirun and `outputs/mlflow.db` (under the launch directory)
    for a single run. `tracker=tensorboard` writes event files into `<run dir>/tensorboard/`.
    """

    kind: str = "none"  # "none", "mlflow" or "tensorboard"
    uri: str | None = None  # an MLflow tracking URI instead of the SQLite default
    experiment: str | None = None  # the MLflow experiment; None = the config's `name`


@dataclass
class Config:
    """Root of the experiment configuration (`configs/config.yaml`)."""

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
    name: str = "paper"
    # What this job trains (`experiment.cli.PIPELINES`): hierarchy (the paper's levels, with the
    # single-resolution baseline beside them), single_resolution (the baseline alone), dqn, ppo.
    learner: str = "hierarchy"
    seed: int = 0
    num_seeds: int = 5
    num_envs: int = 1  # 1 = the paper's sequential algorithm, exactly; > record_every: streaming
    progress: bool = True
    figures: bool = True  # false: no figures (summary.json, tables, Q tables and CSVs only)
    resume: str | None = None
    compile_cache_dir: str | None = ".cache/jax"  # persistent XLA cache; null disables


def register_configs() -> None:
    """Register the schema with Hydra's ConfigStore as `base_config`."""
    from hydra.core.config_store import ConfigStore

    ConfigStore.instance().store(name="base_config", node=Config)


def to_dict(cfg: Config) -> dict:
    """Plain-dict view of the config (for summaries and checkpoints)."""
    return asdict(cfg)
