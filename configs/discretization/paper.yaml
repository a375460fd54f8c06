# Table I of the paper (multires_q.settings.schema.DiscretizationConfig defaults).
# h: [0.5, 0.5]                coarsest spacing h^1 per axis (% chord)
# g_f: 0.2                     refinement factor, h^(j+1) = g_f h^j
# M: 3                         number of levels
# rule: box                    next region: bounding box of the pseudo-goals +- one step (box), or the band around them (band)
# bands: null                  null = delta^j = goal.band g_f^(j-1) (0.05, 0.01, 0.002); or one +-band per level
# area_cost: constant          ranks the pseudo-goals for a capped next region: constant, moment (|c_m|), shape_distance, or a plant output (c_d)
# area_cap: null               most states of a refined level (>= one patch); null: no cap, the box/band rule above unchanged
# area_reference: null         shape_distance's reference shape, one value per state axis
# area_final: false            with a cap, the finest level's goals chosen the same way (as if for one more level): the hierarchy ends at the cost's minimum over the goal set
