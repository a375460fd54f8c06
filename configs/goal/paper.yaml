# The goal of Section VI (multires_q.settings.schema.GoalConfig defaults).
# value: 0.2                   target lift coefficient g of Eq. 13
# band: 0.05                   delta^1: level-1 pseudo-goals are vertices with |c_l - g| <= 0.05
# output: c_l                  the plant output the goal is on (c_l, c_d, c_m or a function plant's)
