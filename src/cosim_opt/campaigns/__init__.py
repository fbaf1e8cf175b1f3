"""Campaigns: what is run over a study and kept in a run directory.

rundir (naming, the lock, new/open, listing: the lifecycle every campaign shares) over store
(the SQLite run store, its schema versions and migrations) and meta (the typed record of a
run); optimisation, sensitivity and doe are the campaigns, peers over that lifecycle.
"""
