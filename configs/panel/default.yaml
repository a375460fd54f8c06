# The panel method behind every c_l table (multires_q.settings.schema.PanelConfig defaults).
# n_panels: null               null = Richardson extrapolation of 64 and 128 panels (6.6e-4 from converged); an even int = a plain solve; [N1, N2] = Richardson of those counts
# cache_dir: .cache/panel      lift tables, keyed by the exact points and every setting that changes them
# use_cache: true              false = solve every table again
# fit: true                    big tables (>= 1,024 shapes per p) from a verified Chebyshev fit in (t, m) of ~113 direct solves; false = every vertex solved
# fit_tol: 1.0e-9              the fit must match direct solves at 32 held-out vertices within this |c_l| (any alpha)
