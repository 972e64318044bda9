"""Runs: the results tree, named seed streams, the shared start, the run record, Algorithm 1's
loop and the grid.
"""
