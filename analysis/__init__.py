"""Analysis of the experiment (Sections 6–8 of Filip et al. 2008).

The computational core (pure functions of arrays):

* the fit of equations 3–5 (psychometric function, 25 % threshold ε̂; the
  Weibull, Gumbel and logistic families are :mod:`experiment.psychometric`,
  shared with the simulated observers): :mod:`analysis.fit`, its solver
  compiled by numba in :mod:`analysis.fit_kernels` (equal to the NumPy reference);
* confidence intervals and the deviance p-value by parametric bootstrap:
  :mod:`analysis.bootstrap`;
* Section 7 (correlation R of σ1–σ3 with ε̂, scaling s, εσ = s·σ3) and the
  validation of Section 8: :mod:`analysis.scaling`.

``analyze results/*.csv`` around it:

* session files and manifest read and validated: :mod:`analysis.data`;
* conditions and the pooled fits of Figures 7–8: :mod:`analysis.groups`;
* every fit, bootstrapped, in parallel: :mod:`analysis.fitting`, in the fork pool
  of :mod:`analysis.parallel` (which draws the figures too);
* Sections 7–8 on the fitted thresholds and the manifest's σ, kA:
  :mod:`analysis.section7`; the saved scaling: :mod:`stimuli.scaling_file`;
* per-observer response times, timeouts and threshold spread:
  :mod:`analysis.observers`; the compression pairs of Figure 13:
  :mod:`analysis.compression`;
* tables, figures, HTML report, the run itself and the command:
  :mod:`analysis.tables`, :mod:`analysis.figures`, :mod:`analysis.report`,
  :mod:`analysis.pipeline`, :mod:`analysis.cli`; settings:
  :mod:`analysis.config`;
* simulated observers writing real session files (tests, benchmarks,
  ``make pilot``): :mod:`analysis.synthetic`, :mod:`analysis.pilot`;
* the image observer's constants fitted to the paper's Table 3:
  :mod:`analysis.calibration`.

Imports stay light (numpy; scipy and numba only when a fit runs, matplotlib only
when a figure is drawn): no renderer, no display.
"""
