"""Learning from trials: BDeu scores with interventions, exact DP edge marginals, DP+MCMC,
K2, the structure front door, and CPT parameters (posterior means and Dirichlet posteriors).

Imports only the top-level compiler modules (``dataset``, ``settings``); nothing here knows
about inference, evaluation, reports or the table writer.
"""
