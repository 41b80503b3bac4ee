"""Simulated and computational observers: Weibull observers, the image observer, its difference metric."""
