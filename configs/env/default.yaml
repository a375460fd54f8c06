# Episode rules shared by learning and evaluation (multires_q.settings.schema.EnvConfig defaults).
# boundary_penalty: 0.0        reward of a step out of the region (Eq. 13 gives 0 when the state stays); terminal
# goal_reward: null            added to the reward of a step onto a pseudo-goal (0 = Eq. 13 alone); null = 1.0 with discretization.area_cap, else 0
# step_cap_factor: 3.0         step cap = factor x the grid's diameter in steps; reaching it truncates (the paper's "lost" agent)
