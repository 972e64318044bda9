"""Shared test set-up: keep torch (imported by later parts of the package) on one thread."""

try:
    import torch
except ImportError:  # the simulator layer does not need torch
    pass
else:
    torch.set_num_threads(1)
