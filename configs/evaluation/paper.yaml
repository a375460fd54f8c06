# The Monte Carlo test of Section VI-B (multires_q.settings.schema.EvaluationConfig defaults).
# runs: 500                    runs per recorded Q table
# random_action_prob: 0.05     "The agent retains a 5% probability of choosing a random action" (uniform over all 2N actions)
# ceiling_runs: 10000          runs of the same test on Q* of every level and the composite agent (the ceiling); 0 skips it
# optimum: false               true = the cost output (discretization.area_cost) where the composite agent ends vs its brute-force minimum over the goal set
# optimum_h: null              that brute force's lattice spacing per axis; null = the finest level's h^M
