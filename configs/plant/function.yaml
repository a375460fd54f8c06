# Any Python function or multires_q Plant, named by its dotted path (resolved as Hydra resolves
# _target_): plant=function plant.target=mypackage.module.name. A plain function
# fn(points[K, N]) -> [K, n_outputs] is declared on the state box (airfoil.axes, airfoil.lower/
# upper) with outputs plant.outputs; a Plant declares its own axes, bounds and outputs.
# Settings: plant.* in docs/configuration.md.
kind: function
