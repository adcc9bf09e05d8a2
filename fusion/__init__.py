"""Fusion: strapdown mechanization, INS error model, discretization, the tightly-coupled filter."""
