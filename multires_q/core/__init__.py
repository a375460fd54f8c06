"""The foundation every layer uses: errors, atomic files, random streams, intervals, float64
scoping, lazy exports, private caches.

Modules: errors, exports, io, precision, rng, stats, trust. Imported by module
(`from multires_q.core import errors`).
"""
