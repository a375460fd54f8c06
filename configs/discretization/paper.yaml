# Table I: h^1 = 0.5 % on both axes, g_f = 0.2, M = 3 levels.
h: [0.5, 0.5]
g_f: 0.2
M: 3
rule: box
bands: null
