"""Campaigns over a study: the store, run directories and their lock, optimisation, sensitivity, DOE."""
