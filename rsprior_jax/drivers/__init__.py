"""The side-effect layer over the pure core: run folders trained through one chunk loop, sweeps,
the studies' reproduction, the benchmark and its sequential baseline, export and analysis.

Nothing in the core (``sim``, ``envs``, ``train``, ``networks``, ``priors``, ``ddqn``,
``buffer``, ``acting``, ``policy``) or in ``analysis`` imports from here.
"""
