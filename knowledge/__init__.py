"""What the robots believe: the plume models (the exact solver and the DDPM), the turbulent mixing
they assume, and the prior knowledge every robot starts with, built from the model's own
description of the environment, never from the world's ground truth (docs/architecture.md §2)."""
