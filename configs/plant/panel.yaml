# NACA 4-digit sections by the inviscid doublet panel method (outputs c_l, c_m; the default), with
# its settings in panel.* (docs/aerodynamics.md). The state is airfoil.axes over
# airfoil.lower/upper; every plant.* setting is in docs/configuration.md.
kind: panel
