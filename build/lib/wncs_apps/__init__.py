"""The command-line applications of wncs-mj, installed under one namespace.

``wncs_apps.training`` is the folder ``training/`` (plants, collect, train, fit-error) and
``wncs_apps.eval`` the folder ``eval/`` (evaluate, replay, reproduce, sweep, experiments,
report): pyproject.toml maps them, so neither shadows a user's own ``training`` or ``eval``.
"""
