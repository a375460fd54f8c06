# The operational stage (multires_q.settings.schema.OperationalConfig defaults): the learned composite
# agent flown in time through morphing dynamics. The actuator constants are chosen, not measured
# (docs/operational.md); units are seconds and % chord.
# enabled: true                fly the composite agent after learning (summary.json "operational")
# starts: 200                  flights per seed, from the Monte Carlo's level-1 start vertices
# actuator: lag                dx/dt = clip((x_cmd - x) / tau, -r_max, r_max); or second_order
# tau_s: [0.2]                 lag time constant; one value, or one per airfoil.axes entry
# rate_max: [1.0]              largest |dx/dt|, % chord per second
# omega: [10.0]                second_order natural frequency (rad/s)
# zeta: [0.7]                  second_order damping ratio
# dt_s: 0.02                   fixed RK4 step (tau / 10)
# horizon_s: 40.0              flight length; a goal sequence's dwell per goal when dwell_s is null
# decision: arrival            next decision on arrival within arrival_tol; or interval
# arrival_tol: 0.05            in spacings of the commanded level, every variable
# decision_interval_s: 1.0     decision=interval: seconds between decisions
# tabu: 0                      the last k distinct commands may not be commanded again, so the
#                              command never cycles in k + 1 or fewer moves (1: no A -> B -> A)
# record_every: 5              RK4 steps per history sample (time resolution of the metrics)
# cl_check_points: 200         trajectory samples where the panel solver checks the table c_l
# cl_tolerance: 1.0e-4         largest accepted |table - panel| at those samples (5 % of +-0.002)
# cl_interpolation: linear     c_l in the table: linear (2^N corners) or cubic (4^N stencil,
#                              O(h^4); the N-D default, where coarse cells are wide)
# plot_runs: 4                 flights drawn in operational.png's small multiples
# goals: null                  a sequence of lift requirements (experiment=paper_sequence)
# dwell_s: null                seconds per goal of the sequence (null: horizon_s each)
