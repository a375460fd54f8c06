# null = the solver's default (accurate to the final goal band; see README "Aerodynamics").
n_panels: null
cache_dir: .cache/panel
use_cache: true
