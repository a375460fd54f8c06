# Section VI: 5,000 episodes per level, Q recorded every 200 episodes.
episodes_per_level: 5000
record_every: 200
learning_rate: 0.5
gamma: 0.9
eps_start: 1.0
eps_end: 0.05
init_from_coarser: false
# Fresh tables start at 1e-7, not 0, so a learned step out of the region (reward 0) ranks
# below an untried action (README, "Initial Q"); agent.q_init=0 is the literal zero table.
q_init: 1.0e-7
q_dtype: float32
snapshot_max_states: 250000
