"""Pure computation: geometry, corner detection, screening, hand-eye solvers, triangulation.

No files, no ports, no printing. Conventions: ``docs/conventions.md``.
"""
