"""Modal analysis, pull-in, noise budget, Allan deviation and sweeps."""
