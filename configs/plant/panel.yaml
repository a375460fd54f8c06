# What the hierarchy morphs (multires_q.settings.schema.PlantConfig defaults; multires_q.plants).
# The default: NACA 4-digit sections by the inviscid doublet panel method (outputs c_l, c_m),
# with its settings in the panel group. The state is airfoil.axes over airfoil.lower/upper.
# kind: panel                  panel (c_l, c_m), neuralfoil (viscous c_l, c_d, c_m), or function
# reynolds: 1000000.0          neuralfoil: chord Reynolds number
# mach: 0.0                    neuralfoil: free-stream Mach number
# model_size: large            neuralfoil: network size (xxsmall ... xxxlarge)
# target: null                 function: 'package.module.name' of a Plant or of fn(points[K, N]) -> [K, n_outputs]
# outputs: [y]                 function: the output names of a plain function
# fixed: {}                    function: values of a Plant's axes that are not in airfoil.axes
