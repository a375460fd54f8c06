# Section VI.B: 500 Monte Carlo runs per recorded Q, 5 % random actions.
runs: 500
random_action_prob: 0.05
