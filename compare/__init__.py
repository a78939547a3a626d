"""compare — run a case with FEM and EFG on identical DOFs, compare, plot, benchmark.

``python -m compare`` is the command line (:mod:`compare.cli`).
"""
