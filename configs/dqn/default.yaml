# DQN on the continuous-shape environment (multires_q.settings.schema.DQNConfig defaults; learner=dqn).
# The budget matches the multiresolution agent's (~163,000 transitions per learner in the default run);
# the other values are the best of the sweep in benchmarks/dqn.json (docs/results.md, "DQN baseline").
# total_steps: 160000          environment transitions per seed
# chunks: 20                   network snapshots tested by Monte Carlo (the learning curve)
# num_envs: 16                 environments stepped side by side
# buffer_size: 50000           replay buffer transitions
# batch_size: 64
# learning_starts: 1000        transitions before the first gradient step
# train_every: 1               vectorised env steps per gradient step
# target_every: 100            vectorised env steps per target-network update
# hidden: [64, 64]             MLP widths
# learning_rate: 0.001         Adam
# gamma: 0.9                   as the tabular agents' (agent.gamma)
# eps_start: 1.0
# eps_end: 0.05
# eps_decay_fraction: 0.5      epsilon anneals linearly over this fraction of total_steps
# tau: 1.0                     target <- tau online + (1 - tau) target; 1 = hard copy
# reward_scale: 100.0          Eq. 13 rewards are ~1e-3 per step
# spacing: null                step per axis; null = the finest level's h^M (the single-resolution grid's)
# cl_source: table             table (the plant's table, interpolated) or solver (panel method every step)
# table_spacing: null          the table's lattice per axis; null = h^M
# cl_interpolation: linear     linear (multilinear) or cubic (4^N stencil: a coarser table serves)
# start: lattice               non-goal lattice points (the single-resolution grid's starts) or uniform
# sweep_seeds: [100, 101, 102]  tuning seeds, disjoint from the reported seeds 0-4
# sweep_runs: 200              Monte Carlo runs per snapshot while tuning
# sweep_learning_rate: [0.0003, 0.001, 0.003]
# sweep_reward_scale: [10.0, 100.0]
# sweep_gamma: [0.9, 0.99]
# sweep_hidden: [[64, 64], [128, 128]]
# sweep_train_every: [1, 2]
