"""Stimulus preparation for the BTF data-reduction experiment (Filip et al. 2008).

The lowest of the three layers (docs/architecture.md, "Layers"): it imports
neither :mod:`experiment` nor :mod:`analysis`.  Where each part of the paper lives:

* the BTF data itself: :mod:`stimuli.materials` — :mod:`~stimuli.materials.btf`
  (container, cache), :mod:`~stimuli.materials.readers` (UBO2003, UTIA),
  :mod:`~stimuli.materials.synth` (synthetic materials traced with Mitsuba);
  Figure 3 (the 81 directions, ``hemi_dist``): :mod:`stimuli.materials.directions`;
* Section 4, Table 1 (σ1, σ2, σ3): :mod:`stimuli.reduction.statistics`, on CIE L*
  from :mod:`stimuli.colour`;
* Section 5, the similarity matrix A: :mod:`stimuli.reduction.similarity`; Table 2
  (substitution index I): :mod:`stimuli.reduction.substitution`; equation 2
  (reconstruction): :mod:`stimuli.reduction.reconstruction`;
* Section 6, the stimuli: :mod:`stimuli.scenes` (objects, environment maps, lights)
  and :mod:`stimuli.render` (the deferred renderer and the Mitsuba ``btf`` plugin);
* Section 9, compression: :mod:`stimuli.compression` (LPCA, LPCA+, sampling maps);
* the file contracts stimuli writes or reads: :mod:`stimuli.manifest`,
  :mod:`stimuli.scaling_file` (with εσ), on :mod:`stimuli.typed_csv` and
  :mod:`stimuli.files`; the one config loader :mod:`stimuli.configfile`;
* the commands: :mod:`stimuli.cli` over :mod:`stimuli.pipeline`, with the
  arguments and error handling every command shares in :mod:`stimuli.cliutil`.

Importing this package is cheap: Mitsuba and drjit are imported only through
:func:`stimuli.variant.mitsuba`, when something is rendered or synthesised.
"""
