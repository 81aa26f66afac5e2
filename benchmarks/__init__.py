"""The studies: each module here is one (``python -m benchmarks.<study>`` from the repository's
root), writing to ``benchmarks/results/<study>/``; what they share is :mod:`benchmarks.harness`.

This file stays empty of imports: ``python -m benchmarks.<study>`` runs it before the study,
which may first set ``JAX_PLATFORMS`` and the like.
"""
