"""Analysis of the experiment (Sections 6–8 of Filip et al. 2008).

* equation 3 and 5 (psychometric function, 25 % threshold ε̂): :mod:`analysis.psychometric`;
* confidence intervals by parametric bootstrap: :mod:`analysis.bootstrap`;
* Section 7 (correlation R of σ1–σ3 with ε̂, scaling s, εσ = s·σ3) and the
  validation of Section 8: :mod:`analysis.scaling`.

Imports stay light (numpy; scipy only when a fit runs): no renderer, no display.
"""
