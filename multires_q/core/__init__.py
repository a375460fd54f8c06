"""The foundation every layer uses: errors, atomic files, random streams, intervals, float64
scoping, lazy exports, private caches.

Imported by module (`from multires_q.core import errors`); docs/architecture.md lists the
modules of every layer.
"""
