"""Simulated and computational observers: Weibull observers, the image observer, its difference metric and
its population model (what the calibration against Table 3 fits)."""
