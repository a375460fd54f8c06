"""Typed experiment configuration: the Hydra schema, its eager validation, and derived values.

The dataclasses below are registered with Hydra's ConfigStore as the schema of
`configs/config.yaml`, so a misspelt key or a value of the wrong type fails at
start-up with Hydra's own message. The entry point converts the composed
DictConfig once (`from_dictconfig`) into these objects; nothing writes back into
them afterwards. Values that only a computation can check (spacing that divides
the range, a goal band that holds a vertex) are checked by `grid`/`multires`
before any learning starts.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING, Any

from multires_q.core.errors import ConfigError

if TYPE_CHECKING:
    from omegaconf import DictConfig

AXIS_NAMES = ("thickness", "camber", "camber_position", "alpha_deg")
PLANT_KINDS = ("panel", "neuralfoil", "function")  # `settings.plant_table.make_plant`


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
    # Added to the reward of a step onto a pseudo-goal; 0 = Eq. 13 alone (the paper's).
    # With a capped area of interest it draws an agent along the goal surface into the patch.
    goal_reward: float = 0.0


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
    """DQN on the continuous-shape environment (`multires_q.agents.dqn`; `experiment=dqn_baseline`).

    The budget is the multiresolution agent's: about 163,000 transitions per learner in the
    default run (3 levels x 5,000 episodes). Defaults: the best of the sweep below.
    """

    enabled: bool = False  # true: this job trains the DQN instead of the tabular agents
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
    """PPO on the continuous-shape environment (`multires_q.agents.ppo`; `experiment=four_dof_ppo`).

    Defaults are PureJaxRL's PPO settings; the N-D experiments set the tuned ones.
    """

    enabled: bool = False  # true: this job trains PPO instead of the tabular agents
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
    goals: list[float] | None = None  # a goal sequence (experiment=goal_sequence); None: off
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
    multiresolution: bool = True  # False: train only the single-resolution baseline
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


def from_dictconfig(cfg: DictConfig) -> Config:
    """Convert a composed DictConfig into typed `Config` objects and validate them."""
    from omegaconf import OmegaConf

    obj = OmegaConf.to_object(cfg)
    if not isinstance(obj, Config):  # composed without the schema (e.g. a bare yaml)
        obj = Config(**{k: v for k, v in obj.items()})
    validate(obj)
    return obj


def to_dict(cfg: Config) -> dict:
    """Plain-dict view of the config (for summaries and checkpoints)."""
    return asdict(cfg)


def _positive_int(name: str, value) -> None:
    if not isinstance(value, int) or isinstance(value, bool) or value <= 0:
        raise ConfigError(f"{name} must be a positive integer, got {value!r}")


def _in_range(name: str, value, lo, hi, *, lo_open=False, hi_open=False) -> None:
    """lo <= value <= hi (or < at an open end), finite; the message names the setting."""
    ok = math.isfinite(value) and (lo < value if lo_open else lo <= value) and (
        value < hi if hi_open else value <= hi)
    if not ok:
        left, right = "(" if lo_open else "[", ")" if hi_open else "]"
        raise ConfigError(f"{name} must lie in {left}{lo}, {hi}{right}, got {value}")


def validate(cfg: Config) -> None:
    """Eager checks of everything that does not need a grid or a panel table.

    These are the checks a user sees (each message names the setting and the value); the
    library layers keep only type and shape guards, and a check that both need is defined
    once, in the library, and called here with the config's setting name.
    """
    _validate_plant(cfg.plant)
    _validate_state(cfg.airfoil, cfg.discretization, naca=cfg.plant.kind != "function")
    _validate_discretization(cfg)
    _validate_agent(cfg.agent)
    _validate_run(cfg)
    if cfg.plant.kind != "function":
        _validate_airfoil_box(cfg.airfoil)
    _validate_limits(cfg.limits)
    _validate_dqn(cfg.dqn)
    _validate_ppo(cfg.ppo)
    if cfg.dqn.enabled and cfg.ppo.enabled:
        raise ConfigError("dqn.enabled and ppo.enabled are both true: a job trains one of them")
    _validate_operational(cfg.operational, len(cfg.airfoil.axes))
    _validate_tracker(cfg.tracker)


def _validate_limits(lim: LimitsConfig) -> None:
    """Positive limits; the memory fraction in (0, 1]."""
    _positive_int("limits.max_states_per_level", lim.max_states_per_level)
    if lim.max_memory_gib is not None and not (math.isfinite(lim.max_memory_gib)
                                               and lim.max_memory_gib > 0):
        raise ConfigError(f"limits.max_memory_gib must be > 0 (or null), got "
                          f"{lim.max_memory_gib}")
    _in_range("limits.memory_fraction", lim.memory_fraction, 0, 1, lo_open=True)


def plant_outputs(kind: str) -> tuple[str, ...] | None:
    """The output names of a built-in airfoil plant (None for a function plant)."""
    if kind == "panel":
        from multires_q.plants.panel import PanelPlant

        return tuple(o.name for o in PanelPlant.outputs)
    if kind == "neuralfoil":
        from multires_q.plants.neuralfoil import NeuralFoilPlant

        return tuple(o.name for o in NeuralFoilPlant.outputs)
    return None


def _validate_plant(p: PlantConfig) -> None:
    """A known plant kind; the settings a plant needs that no plant object is needed to check."""
    if p.kind not in PLANT_KINDS:
        raise ConfigError(f"plant.kind must be one of {PLANT_KINDS}, got {p.kind!r}")
    if p.kind == "function" and not p.target:
        raise ConfigError("plant.kind=function needs plant.target='package.module.name' (a "
                          "function of points[K, N], or a multires_q Plant)")
    if p.kind == "function" and not p.outputs:
        raise ConfigError("plant.outputs must name at least one output, got []")


def _validate_state(a: AirfoilConfig, d: DiscretizationConfig, naca: bool = True) -> None:
    """The state variables, their box and their coarsest spacing (NACA axes for an airfoil)."""
    n = len(a.axes)
    if n == 0:
        raise ConfigError("airfoil.axes must name at least one state variable, got []")
    for axis in a.axes:
        if naca and axis not in AXIS_NAMES:
            raise ConfigError(f"airfoil.axes: unknown axis {axis!r}; choose from {AXIS_NAMES}")
    if len(set(a.axes)) != n:
        raise ConfigError(f"airfoil.axes must not repeat an axis, got {a.axes}")
    for key, seq in (("airfoil.lower", a.lower), ("airfoil.upper", a.upper),
                     ("discretization.h", d.h)):
        if len(seq) != n:
            raise ConfigError(f"{key} needs one value per axis {a.axes}, got {list(seq)}")
    for axis, lo, hi in zip(a.axes, a.lower, a.upper, strict=True):
        if not (math.isfinite(lo) and math.isfinite(hi)) or lo >= hi:
            raise ConfigError(
                f"airfoil.lower/upper for {axis}: need lower < upper, got [{lo}, {hi}]"
            )
    for axis, h in zip(a.axes, d.h, strict=True):
        if not (h > 0 and math.isfinite(h)):
            raise ConfigError(f"discretization.h for {axis} must be > 0, got {h}")


def _validate_discretization(cfg: Config) -> None:
    """g_f, M, the region rule, the goal and its bands."""
    from multires_q.discretization.hierarchy import check_g_f, check_M
    from multires_q.discretization.refine import RULES

    d = cfg.discretization
    check_g_f(d.g_f, name="discretization.g_f")
    check_M(d.M, name="discretization.M")
    if d.rule not in RULES:
        raise ConfigError(f"discretization.rule must be one of {RULES}, got {d.rule!r}")
    _validate_area(cfg)
    if d.bands is not None:
        if len(d.bands) != d.M:
            raise ConfigError(
                f"discretization.bands needs M = {d.M} values, got {len(d.bands)}: {list(d.bands)}"
            )
        for j, b in enumerate(d.bands, start=1):
            if not b > 0:
                raise ConfigError(f"discretization.bands[{j}] must be > 0, got {b}")
    if not (cfg.goal.band > 0 and math.isfinite(cfg.goal.band)):
        raise ConfigError(f"goal.band must be > 0, got {cfg.goal.band}")
    if not math.isfinite(cfg.goal.value):
        raise ConfigError(f"goal.value must be finite, got {cfg.goal.value}")


def _validate_area(cfg: Config) -> None:
    """The cost-chosen area of interest: a known cost, its reference, a cap >= one patch."""
    from multires_q.discretization.area import COSTS, check_cap

    d = cfg.discretization
    outputs = plant_outputs(cfg.plant.kind)  # None: a function plant, checked once it is made
    if not (isinstance(d.area_cost, str) and d.area_cost) or (
            outputs is not None and d.area_cost not in COSTS + outputs):
        raise ConfigError(f"discretization.area_cost must be one of {COSTS} or an output of "
                          f"plant={cfg.plant.kind} {list(outputs or ())}, got {d.area_cost!r}")
    if outputs is not None and cfg.goal.output not in outputs:
        raise ConfigError(f"goal.output must be an output of plant={cfg.plant.kind} "
                          f"{list(outputs)}, got {cfg.goal.output!r}")
    n = len(cfg.airfoil.axes)
    if d.area_cost == "shape_distance" and (d.area_reference is None
                                            or len(d.area_reference) != n):
        raise ConfigError(
            f"discretization.area_cost=shape_distance needs discretization.area_reference with "
            f"one value per state axis ({n}), got {d.area_reference}"
        )
    h = [float(x) for x in d.h]
    if not isinstance(d.area_final, bool):
        raise ConfigError(f"discretization.area_final must be true or false, got "
                          f"{d.area_final!r}")
    for _ in range(d.M - (0 if d.area_final else 1)):  # each refinement's cap against one
        # patch (h^j -> h^(j+1)); area_final: the finest level's goals too
        h_next = [x * d.g_f for x in h]
        check_cap(d.area_cap, h, h_next, name="discretization.area_cap")
        h = h_next


def _validate_agent(ag: AgentConfig) -> None:
    """Eq. 1's parameters, the epsilon schedule, the fresh table and the episode budget."""
    from multires_q.learning.learner import check_chunking
    from multires_q.learning.td import check_algorithm

    _positive_int("agent.episodes_per_level", ag.episodes_per_level)
    _positive_int("agent.record_every", ag.record_every)
    check_chunking(ag.episodes_per_level, ag.record_every,
                   names=("agent.episodes_per_level", "agent.record_every"))
    _in_range("agent.learning_rate", ag.learning_rate, 0, 1, lo_open=True)
    _in_range("agent.gamma", ag.gamma, 0, 1, hi_open=True)
    _in_range("agent.eps_start", ag.eps_start, 0, 1)
    _in_range("agent.eps_end", ag.eps_end, 0, 1)
    if not (math.isfinite(ag.q_init) and ag.q_init >= 0):
        # Negative would rank an untried action below a learned exit (Q = 0 with the default
        # boundary penalty): the opposite of what q_init is for (README, "Initial Q").
        raise ConfigError(f"agent.q_init must be a finite number >= 0, got {ag.q_init}")
    if ag.q_dtype not in ("float32", "float64"):
        raise ConfigError(f"agent.q_dtype must be 'float32' or 'float64', got {ag.q_dtype!r}")
    _positive_int("agent.snapshot_max_states", ag.snapshot_max_states)
    check_algorithm(ag.algorithm, name="agent.algorithm")
    hold = ag.eps_hold_episodes
    if not isinstance(hold, int) or isinstance(hold, bool) or not 0 <= hold < ag.episodes_per_level:
        raise ConfigError(f"agent.eps_hold_episodes must be an integer in [0, "
                          f"agent.episodes_per_level = {ag.episodes_per_level}), got {hold!r}")


def _validate_run(cfg: Config) -> None:
    """Seeds, parallel episodes, evaluation, episode rules, baseline, panel counts."""
    from multires_q.learning.learner import check_chunking

    if not isinstance(cfg.seed, int) or cfg.seed < 0:
        raise ConfigError(f"seed must be an integer >= 0, got {cfg.seed!r}")
    _positive_int("num_seeds", cfg.num_seeds)
    _positive_int("num_envs", cfg.num_envs)
    ev, b = cfg.evaluation, cfg.baseline
    _positive_int("evaluation.runs", ev.runs)
    if not isinstance(ev.ceiling_runs, int) or ev.ceiling_runs < 0:
        raise ConfigError(f"evaluation.ceiling_runs must be an integer >= 0, got "
                          f"{ev.ceiling_runs!r}")
    _in_range("evaluation.random_action_prob", ev.random_action_prob, 0, 1)
    if ev.optimum_h is not None:
        if len(ev.optimum_h) != len(cfg.airfoil.axes) or not all(
                math.isfinite(h) and h > 0 for h in ev.optimum_h):
            raise ConfigError(f"evaluation.optimum_h needs one spacing > 0 per axis "
                              f"{cfg.airfoil.axes}, got {list(ev.optimum_h)}")
    if not cfg.env.step_cap_factor > 0:
        raise ConfigError(f"env.step_cap_factor must be > 0, got {cfg.env.step_cap_factor}")
    if not (math.isfinite(cfg.env.goal_reward) and cfg.env.goal_reward >= 0):
        raise ConfigError(f"env.goal_reward must be a finite number >= 0, got "
                          f"{cfg.env.goal_reward}")
    if not math.isfinite(cfg.env.boundary_penalty):
        raise ConfigError(f"env.boundary_penalty must be finite, got {cfg.env.boundary_penalty}")
    if b.episodes is not None:
        _positive_int("baseline.episodes", b.episodes)
        check_chunking(b.episodes, cfg.agent.record_every,
                       names=("baseline.episodes", "agent.record_every"))
    if b.num_envs is not None:
        _positive_int("baseline.num_envs", b.num_envs)
    if b.eps_decay_episodes is not None:
        _positive_int("baseline.eps_decay_episodes", b.eps_decay_episodes)
    _positive_int("baseline.max_states", b.max_states)
    if cfg.panel.n_panels is not None:
        from multires_q.plants.panel import panel_counts

        panel_counts(cfg.panel.n_panels, name="panel.n_panels")
    if not isinstance(cfg.panel.fit, bool):
        raise ConfigError(f"panel.fit must be true or false, got {cfg.panel.fit!r}")
    from multires_q.aero.fit import validate_fit

    validate_fit(cfg.panel.fit_tol)
    if not cfg.multiresolution and not b.enabled:
        raise ConfigError("multiresolution=false needs baseline.enabled=true: nothing to train")


TRACKER_PACKAGES = {"none": None, "mlflow": "mlflow", "tensorboard": "tensorboard"}


def _validate_tracker(t: TrackerConfig) -> None:
    """A known tracker kind whose package is installed: found now, not after the run."""
    import importlib.util

    if t.kind not in TRACKER_PACKAGES:
        raise ConfigError(f"tracker.kind must be one of {sorted(TRACKER_PACKAGES)}, got "
                          f"{t.kind!r}")
    package = TRACKER_PACKAGES[t.kind]
    if package and importlib.util.find_spec(package) is None:
        raise ConfigError(f"tracker={t.kind} needs the {package} package: "
                          f"pip install -e '.[track]'")


def _validate_airfoil_box(a: AirfoilConfig) -> None:
    """Every corner of the state box (and the fixed parameters) is a valid NACA 4-digit section."""
    import itertools

    import numpy as np

    from multires_q.aero.airfoil import validate_naca4

    fixed = {"thickness": a.thickness, "camber": a.camber,
             "camber_position": a.camber_position, "alpha_deg": a.alpha_deg}
    ranges = {name: ((a.lower[a.axes.index(name)], a.upper[a.axes.index(name)])
                     if name in a.axes else (fixed[name],)) for name in AXIS_NAMES}
    corners = np.array(list(itertools.product(*ranges.values())), dtype=np.float64)
    where = "airfoil.lower/upper" if a.axes else "airfoil"
    try:
        validate_naca4(corners[:, 0], corners[:, 1], corners[:, 2])
    except ConfigError as err:
        raise ConfigError(f"{where} (axes {a.axes}): {err}") from None
    alpha = corners[:, 3]
    if np.any(np.abs(alpha) > 30.0) or not np.all(np.isfinite(alpha)):
        raise ConfigError(f"{where}: alpha_deg must lie in [-30, 30], got range "
                          f"[{alpha.min()}, {alpha.max()}]")


def _validate_dqn(q: DQNConfig) -> None:
    """The DQN's settings that need no environment (the rest: `multires_q.agents.dqn`)."""
    _in_range("dqn.learning_rate", q.learning_rate, 0, 1, lo_open=True)
    _in_range("dqn.gamma", q.gamma, 0, 1, hi_open=True)
    _in_range("dqn.eps_start", q.eps_start, 0, 1)
    _in_range("dqn.eps_end", q.eps_end, 0, 1)
    _in_range("dqn.eps_decay_fraction", q.eps_decay_fraction, 0, 1)
    _in_range("dqn.tau", q.tau, 0, 1, lo_open=True)
    if not (math.isfinite(q.reward_scale) and q.reward_scale > 0):
        raise ConfigError(f"dqn.reward_scale must be > 0, got {q.reward_scale}")
    _validate_task("dqn", q)


def _validate_task(group: str, q: ContinuousTaskConfig) -> None:
    """The continuous task's settings and the tuning sweep's seeds of `group` (dqn, ppo)."""
    if q.cl_source not in ("table", "solver"):
        raise ConfigError(f"{group}.cl_source must be 'table' or 'solver', got {q.cl_source!r}")
    if q.start not in ("lattice", "uniform"):
        raise ConfigError(f"{group}.start must be 'lattice' or 'uniform', got {q.start!r}")
    if q.cl_interpolation not in ("linear", "cubic"):
        raise ConfigError(f"{group}.cl_interpolation must be 'linear' or 'cubic', got "
                          f"{q.cl_interpolation!r}")
    for name in ("spacing", "table_spacing"):
        v = getattr(q, name)
        if v is not None and not all(isinstance(h, int | float) and not isinstance(h, bool)
                                     and math.isfinite(h) and h > 0 for h in v):
            raise ConfigError(f"{group}.{name} must be null or positive numbers, got {v!r}")
    _positive_int(f"{group}.sweep_runs", q.sweep_runs)
    if not q.sweep_seeds:
        raise ConfigError(f"{group}.sweep_seeds must list at least one seed, got []")


def _validate_ppo(q: PPOConfig) -> None:
    """PPO's settings that need no environment (the rest: `multires_q.agents.ppo`)."""
    _in_range("ppo.learning_rate", q.learning_rate, 0, 1, lo_open=True)
    _in_range("ppo.gamma", q.gamma, 0, 1, hi_open=True)
    _in_range("ppo.gae_lambda", q.gae_lambda, 0, 1)
    _in_range("ppo.clip_eps", q.clip_eps, 0, 10, lo_open=True)
    _in_range("ppo.ent_coef", q.ent_coef, 0, 10)
    _in_range("ppo.vf_coef", q.vf_coef, 0, 100, lo_open=True)
    _in_range("ppo.max_grad_norm", q.max_grad_norm, 0, 1e6, lo_open=True)
    if not (math.isfinite(q.reward_scale) and q.reward_scale > 0):
        raise ConfigError(f"ppo.reward_scale must be > 0, got {q.reward_scale}")
    _validate_task("ppo", q)


def _validate_operational(op: OperationalConfig, n_axes: int) -> None:
    """The dynamics, the decision rule, the horizon and the goal sequence."""
    from multires_q.operational.dynamics import ACTUATORS
    from multires_q.operational.flight import CL_INTERPOLATIONS, DECISIONS

    if op.actuator not in ACTUATORS:
        raise ConfigError(f"operational.actuator must be one of {ACTUATORS}, got {op.actuator!r}")
    if op.decision not in DECISIONS:
        raise ConfigError(f"operational.decision must be one of {DECISIONS}, got "
                          f"{op.decision!r}")
    for name in ("tau_s", "rate_max", "omega", "zeta"):
        values = list(getattr(op, name))
        if len(values) not in (1, n_axes):
            raise ConfigError(f"operational.{name} needs 1 or {n_axes} values (one per axis), "
                              f"got {values}")
        for v in values:
            _in_range(f"operational.{name}", v, 0, math.inf, lo_open=True, hi_open=True)
    _positive_int("operational.starts", op.starts)
    _positive_int("operational.record_every", op.record_every)
    _positive_int("operational.plot_runs", op.plot_runs)
    if op.cl_interpolation not in CL_INTERPOLATIONS:
        raise ConfigError(f"operational.cl_interpolation must be one of {CL_INTERPOLATIONS}, "
                          f"got {op.cl_interpolation!r}")
    if not isinstance(op.tabu, int) or op.tabu < 0:
        raise ConfigError(f"operational.tabu must be an integer >= 0, got {op.tabu!r}")
    if not isinstance(op.cl_check_points, int) or op.cl_check_points < 0:
        raise ConfigError(f"operational.cl_check_points must be an integer >= 0, got "
                          f"{op.cl_check_points!r}")
    for name in ("dt_s", "horizon_s", "arrival_tol", "decision_interval_s", "cl_tolerance"):
        _in_range(f"operational.{name}", getattr(op, name), 0, math.inf, lo_open=True,
                  hi_open=True)
    if op.arrival_tol >= 0.5:  # within tolerance must mean "nearest to the commanded vertex"
        raise ConfigError(f"operational.arrival_tol must be < 0.5 spacings, got {op.arrival_tol}")
    if op.horizon_s < op.dt_s * op.record_every:
        raise ConfigError(f"operational.horizon_s={op.horizon_s} is shorter than one sample "
                          f"(dt_s x record_every = {op.dt_s * op.record_every})")
    if op.goals is not None:
        if len(op.goals) == 0:
            raise ConfigError("operational.goals must list at least one goal, got []")
        for k, g in enumerate(op.goals):
            if not math.isfinite(g):
                raise ConfigError(f"operational.goals[{k}] must be finite, got {g}")
        if op.dwell_s is not None:
            if len(op.dwell_s) != len(op.goals):
                raise ConfigError(f"operational.dwell_s needs one value per goal "
                                  f"({len(op.goals)}), got {list(op.dwell_s)}")
            for k, d in enumerate(op.dwell_s):
                if not (math.isfinite(d) and d >= op.dt_s * op.record_every):
                    raise ConfigError(f"operational.dwell_s[{k}] must be at least one sample "
                                      f"({op.dt_s * op.record_every} s), got {d}")


def level_bands(cfg: Config) -> list[float]:
    """Goal band per level: explicit list, or delta^j = delta^1 g_f^(j-1) (0.05, 0.01, 0.002)."""
    from multires_q.discretization.hierarchy import make_schedule

    d = cfg.discretization
    return list(make_schedule(tuple(d.h), d.g_f, d.M, bands=d.bands, delta1=cfg.goal.band).bands)
