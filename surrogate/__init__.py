"""Neural surrogate of the physics solver (PyTorch + Lightning)."""
