"""The psychophysical experiment of Section 6: observers, trials, session files.

The middle layer (docs/architecture.md, "Layers"): it may import :mod:`stimuli`,
never :mod:`analysis`.

* ψ of equations 3–5 and the 25 % threshold ε̂: :mod:`experiment.psychometric`,
  shared by the simulated observers here and the fitter in :mod:`analysis.fit`;
* a session: :mod:`experiment.config`, :mod:`experiment.schedule` (randomised,
  split into sessions), :mod:`experiment.window` (the only PsychoPy import),
  :mod:`experiment.run`, :mod:`experiment.cli`;
* its data: :mod:`experiment.session_file` (one fsynced row per trial) and, for
  simulated observers, :mod:`experiment.predictions_file`;
* simulated and computational observers: :mod:`experiment.observers` and
  :mod:`experiment.simulate`.
"""
