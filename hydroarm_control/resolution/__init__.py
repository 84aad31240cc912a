"""Redundancy resolution (eqs 14-34) and the optimal method; see base.py and registry."""
