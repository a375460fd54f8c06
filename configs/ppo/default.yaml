# PPO on the continuous-shape environment (multires_q.settings.schema.PPOConfig defaults; learner=ppo).
# PureJaxRL's PPO settings; the N-D experiments set the tuned ones (benchmarks/function_approximation.json).
# total_steps: 1024000         environment transitions per seed
# chunks: 20                   policy snapshots tested by Monte Carlo (the learning curve)
# num_envs: 16                 environments stepped side by side
# num_steps: 128               rollout length per environment between updates
# update_epochs: 4             passes over each rollout
# num_minibatches: 4           minibatches per pass
# hidden: [64, 64]             MLP widths (policy and value)
# learning_rate: 0.00025       Adam, annealed linearly to 0 when anneal_lr
# anneal_lr: true
# gamma: 0.99
# gae_lambda: 0.95
# clip_eps: 0.2                surrogate and value clip range
# ent_coef: 0.01               entropy bonus
# vf_coef: 0.5
# max_grad_norm: 0.5
# reward_scale: 100.0          Eq. 13 rewards are ~1e-3 per step
# spacing: null                step per axis; null = the finest level's h^M
# cl_source: table             table (the plant's table) or solver (panel method every step)
# table_spacing: null          the table's lattice per axis; null = h^M
# cl_interpolation: linear     linear (multilinear) or cubic (4^N stencil: a coarser table serves)
# start: lattice               non-goal lattice points or uniform
# sweep_seeds: [100, 101, 102]  tuning seeds, disjoint from the reported seeds 0-4
# sweep_runs: 200              Monte Carlo runs per snapshot while tuning
# sweep_learning_rate: [0.00025, 0.001]
# sweep_ent_coef: [0.0, 0.01]
# sweep_gamma: [0.99]
# sweep_hidden: [[64, 64]]
