"""The simulator: tracks, cameras, the expert, the gymnasium env and the fleet of cars. Never
imports torch.
"""
