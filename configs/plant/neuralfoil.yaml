# NACA 4-digit sections by NeuralFoil (viscous c_l, c_d, c_m; a surrogate of XFOIL's viscous
# mode), pip install -e '.[viscous]'. Settings: plant.* in docs/configuration.md.
kind: neuralfoil
