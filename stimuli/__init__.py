"""Stimulus preparation for the BTF data-reduction experiment (Filip et al. 2008).

Where each part of the paper lives:

* Section 4, Table 1 (σ1, σ2, σ3): :mod:`stimuli.reduction.statistics`, on CIE L* from :mod:`stimuli.colour`;
* Section 5, the similarity matrix A: :mod:`stimuli.reduction.similarity`;
* Section 5, Table 2 (substitution index I): :mod:`stimuli.reduction.substitution`;
* Section 5, equation 2 (reconstruction): :mod:`stimuli.reduction.reconstruction`;
* Figure 3 (the 81 directions, ``hemiDist``): :mod:`stimuli.materials.directions`;
* the BTF data itself: :mod:`stimuli.materials.btf` (container, cache), :mod:`stimuli.materials.readers`
  (UBO2003, UTIA), :mod:`stimuli.materials.synth` (synthetic materials traced with Mitsuba).

Importing this package is cheap: Mitsuba and drjit are imported only by the
modules that render or synthesise.
"""
