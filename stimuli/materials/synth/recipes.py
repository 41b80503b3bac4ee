"""The synthetic material recipes: stand-ins for the paper's BTF samples.

Each recipe is a frozen dataclass of parameters whose :meth:`Recipe.surface`
builds one periodic tile (:class:`~stimuli.materials.synth.heightfield.Surface`) at a
given grid resolution from a seeded generator.  Lengths and heights are in
tile units (the tile is 1 wide and maps onto ``size × size`` texels), so a
recipe looks the same at every spatial size, only sampled more finely.

The paper's set (Filip et al. 2008, Section 4, Table 1): ``alu``, ``corduroy``,
``fabric_dark``, ``leather_dark``, ``leather_light``, ``impalla``, ``wood_dark``,
``wool``.  Its validation set (Section 8, Figure 12): ``fabric_light``,
``leather_real``, ``proposte``, ``pulli``, ``wallpaper``, ``wood_light``.

Colours are linear-sRGB reflectances.  The parameters were tuned so that the
standard deviations of σ1 and σ3 (L* units) fall near Table 1 and, above all,
keep its order: the deep structured samples (tiles with pointing, corduroy) at
the top of σ3, the smooth ones (leathers, lacquered wood) at the bottom.

Where they land (seed 2008, 64×64 texels, 81×81 directions, supersample 2;
standard deviations, i.e. square roots of the σ variances, in L*; the paper's
Table 1 values in brackets)::

    recipe          sd σ1         sd σ2         sd σ3
    alu             30.1 (26.1)   30.0 (26.4)    8.5 (8.6)
    corduroy        18.1 (22.7)   16.8 (18.4)   13.0 (11.5)
    fabric_dark     13.0 (16.1)   12.9 (14.0)    7.1 (6.8)
    leather_dark    15.1 (18.5)   15.0 (18.6)    3.8 (3.6)
    leather_light   16.9 (25.6)   16.8 (15.1)    4.6 (4.2)
    impalla         25.8 (29.5)   25.1 (19.4)   18.8 (17.5)
    wood_dark       13.4 (13.9)   12.9 (13.8)    3.8 (4.5)
    wool            15.3 (22.2)   15.0 (14.8)    8.4 (7.9)
    fabric_light    16.1          15.4           8.9
    leather_real    13.1          12.1           7.8
    proposte        15.8          13.1          12.8
    pulli           16.9          15.6          12.4
    wallpaper       13.6          11.6           7.5
    wood_light      20.9          20.6           4.0

σ3 is close to Table 1 and in nearly its order; σ1 is mostly lower than the
paper's (measured data probably add camera noise, registration error and
inter-reflections that a height field with a cheap fill term lacks).  σ2 sits
just below σ1, as it must for variances of the same data (σ2 ≤ σ1; the paper's
σ2 > σ1 for two samples is one of its inconsistencies: docs/architecture.md,
"Statistics units and the sd/variance reading").  At 32 texels σ3 comes out 3–18 % lower (fine structure
averages out within a texel) and keeps the order.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stimuli.materials.synth import heightfield as hf
from stimuli.materials.synth.heightfield import Surface


def _rgb(c):
    return np.asarray(c, dtype=np.float64)


def _tint(base, n, rng, amount, kmax=6.0, beta=3.0):
    """Albedo ``base`` (3,) modulated by smooth multiplicative noise of relative ``amount``."""
    m = np.exp(amount * hf.spectral_noise(n, rng, kmax=kmax, beta=beta))
    return np.clip(_rgb(base)[None, None, :] * m[..., None], 0.0, 1.0)


@dataclass(frozen=True)
class Recipe:
    """Base of the recipes: a name and the paper sample it stands in for."""

    name: str = ""
    echoes: str = ""

    def surface(self, n: int, rng: np.random.Generator) -> Surface:  # pragma: no cover
        raise NotImplementedError


# --- the paper's eight samples -------------------------------------------------------

@dataclass(frozen=True)
class BrushedProfile(Recipe):
    """Aluminium profile (paper: *alu*): brushed, strongly anisotropic metal with
    the machined grooves of an extruded profile.

    Lands and V-grooves run along s; fine brush marks (noise stretched along s)
    and a GGX lobe narrow along the brushing direction, wide across it.
    """

    grooves: int = 4
    groove_width: float = 0.35      # fraction of the period
    depth: float = 0.016
    brush_amp: float = 0.0008
    f0: tuple = (0.7, 0.71, 0.72)
    alpha_along: float = 0.22
    alpha_across: float = 0.6
    albedo: tuple = (0.12, 0.12, 0.13)
    ambient: float = 0.05

    def surface(self, n, rng):
        x, y = hf.grid(n)
        f = (y * self.grooves) % 1.0
        w = self.groove_width
        # V groove with rounded bottom, centred in the period
        d = np.abs(f - 0.5) / (w / 2)
        groove = np.clip(1.0 - d, 0.0, 1.0) ** 1.5
        brush = hf.spectral_noise(n, rng, kmax=3.0, kmin=1.0, beta=1.5, stretch=(1.0, 16.0))
        h = -self.depth * groove + self.brush_amp * brush
        dirt = hf.spectral_noise(n, rng, kmax=8.0, beta=2.0)
        alb = _rgb(self.albedo)[None, None] * (1.0 + 0.6 * groove + 0.2 * dirt)[..., None]
        rough = np.stack([np.full((n, n), self.alpha_along),
                          np.full((n, n), self.alpha_across) * (1.0 + 0.3 * groove)], -1)
        return Surface(h, albedo=np.clip(alb, 0, 1), specular=_rgb(self.f0), roughness=rough,
                       tangent_angle=0.0, ambient=self.ambient)


@dataclass(frozen=True)
class Corduroy(Recipe):
    """Corduroy fabric (paper: *corduroy*): deep rounded wales of cut pile with
    narrow valleys, fibre noise, a warm brown dye, a faint sheen along the pile."""

    wales: int = 6
    depth: float = 0.055
    sharpness: float = 0.45
    gap: float = 0.15
    pile_amp: float = 0.004
    albedo: tuple = (0.42, 0.22, 0.08)
    valley_dark: float = 0.45
    f0: float = 0.02
    alpha: float = 0.55
    ambient: float = 0.06

    def surface(self, n, rng):
        rib = hf.ribs(n, self.wales, axis=1, sharpness=self.sharpness, gap=self.gap)
        pile = hf.spectral_noise(n, rng, kmax=12.0, kmin=3.0, beta=1.0, stretch=(4.0, 1.0))
        h = self.depth * rib + self.pile_amp * pile
        alb = _tint(self.albedo, n, rng, 0.12) * (1.0 - self.valley_dark * (1.0 - rib))[..., None]
        return Surface(h, albedo=alb, specular=self.f0, roughness=(self.alpha, self.alpha * 1.6),
                       tangent_angle=np.pi / 2, ambient=self.ambient)


@dataclass(frozen=True)
class Woven(Recipe):
    """Woven cloth.  As *fabric_dark* it echoes the paper's dark cushion fabric
    (*fabric d.*): a dense twill of dark dyed threads; as *fabric_light* the
    validation set's light fabric; as *proposte* its cushion fabric with a
    two-tone woven pattern."""

    threads: int = 12
    twill: int = 2
    depth: float = 0.009
    fuzz: float = 0.0008
    albedo: tuple = (0.07, 0.055, 0.065)
    albedo2: tuple | None = None    # second yarn colour: weft threads, for patterns
    pattern_stripes: int = 0        # >0: the weft colour alternates in bands
    thread_var: float = 0.12
    f0: float = 0.04
    alpha: float = 0.25
    ambient: float = 0.0

    def surface(self, n, rng):
        h0, ang, warp = hf.weave(n, self.threads, twill=self.twill)
        fuzz = hf.spectral_noise(n, rng, kmax=48.0, kmin=10.0, beta=1.0)
        h = self.depth * h0 / max(h0.max(), 1e-9) + self.fuzz * fuzz
        # per-thread brightness variation (slubs), constant along each thread
        x, y = hf.grid(n)
        tv_warp = rng.standard_normal(self.threads)[(x * self.threads).astype(int) % self.threads]
        tv_weft = rng.standard_normal(self.threads)[(y * self.threads).astype(int) % self.threads]
        tv = np.where(warp, tv_warp, tv_weft)
        a1 = _rgb(self.albedo)
        a2 = a1 if self.albedo2 is None else _rgb(self.albedo2)
        weft_col = np.broadcast_to(a2, (n, n, 3))
        if self.pattern_stripes:
            band = (np.floor(y * self.pattern_stripes) % 2 == 0)[..., None]
            weft_col = np.where(band, a2, a1)
        col = np.where(warp[..., None], a1, weft_col)
        # threads darken towards their edges, where they dive under their neighbours
        shade = 0.55 + 0.45 * np.clip(h0 / max(h0.max(), 1e-9), 0, 1)
        alb = col * (np.exp(self.thread_var * tv) * shade)[..., None]
        return Surface(h, albedo=np.clip(alb, 0, 1), specular=self.f0,
                       roughness=(self.alpha * 0.6, self.alpha * 1.4), tangent_angle=ang,
                       ambient=self.ambient)


@dataclass(frozen=True)
class Leather(Recipe):
    """Leather.  *leather_dark* / *leather_light* echo the paper's artificial dark and
    light leathers (*leather d.*, *leather l.*): a shallow, regular embossed grain of
    cells separated by fine creases, semi-glossy finish; *leather_real* the validation
    set's real light leather: coarser, irregular grain and mottled colour."""

    cells: int = 20
    crease_depth: float = 0.002
    crease_width: float = 0.12     # in cell units
    bump_amp: float = 0.0006
    irregular: float = 0.0         # warp of the cell pattern by noise, in cell units
    albedo: tuple = (0.05, 0.04, 0.035)
    mottle: float = 0.06
    crease_dark: float = 0.1
    f0: float = 0.04
    alpha: float = 0.18
    ambient: float = 0.05

    def surface(self, n, rng):
        f1, f2, ident = hf.worley(n, rng, self.cells)
        border = f2 - f1
        crease = 1.0 - hf.smoothstep(0.0, self.crease_width, border)
        if self.irregular:
            crease = np.clip(crease * (1.0 + self.irregular * hf.spectral_noise(n, rng, kmax=10.0)), 0, 1)
        dome = np.sqrt(np.clip(1.0 - (f1 / 0.8) ** 2, 0.0, 1.0))
        fine = hf.spectral_noise(n, rng, kmax=48.0, kmin=16.0, beta=1.0)
        h = -self.crease_depth * crease + self.bump_amp * (0.6 * dome + 0.4 * fine)
        alb = _tint(self.albedo, n, rng, self.mottle, kmax=12.0) * (1.0 - self.crease_dark * crease)[..., None]
        rough = self.alpha * (1.0 + 0.5 * crease)
        return Surface(h, albedo=alb, specular=self.f0, roughness=np.stack([rough, rough], -1),
                       ambient=self.ambient)


@dataclass(frozen=True)
class GlazedTiles(Recipe):
    """Glazed ceramic tiles with deep white pointing (paper: *impalla*): glossy,
    slightly domed, colourful tile faces separated by deep, rough, bright joints."""

    tiles: int = 2
    joint: float = 0.07
    bevel: float = 0.02
    depth: float = 0.04
    glaze: tuple = (0.45, 0.13, 0.04)
    glaze_var: float = 0.35
    pointing: tuple = (0.72, 0.70, 0.66)
    f0: float = 0.05
    alpha: float = 0.08
    ambient: float = 0.15

    def surface(self, n, rng):
        top, ident, edge = hf.tile_grid(n, self.tiles, self.tiles, self.joint, self.bevel)
        sand = hf.spectral_noise(n, rng, kmax=48.0, kmin=12.0, beta=1.0)
        wave = hf.spectral_noise(n, rng, kmax=6.0, beta=3.0)
        dome = hf.smoothstep(0.0, 0.25 / self.tiles, edge)
        h = self.depth * (top * (1.0 + 0.05 * dome + 0.02 * wave)) + 0.0015 * (1.0 - top) * sand
        # glaze: per-tile shade and a flowing pattern inside the face
        per_tile = np.exp(0.25 * rng.standard_normal(self.tiles * self.tiles))[ident]
        flow = hf.spectral_noise(n, rng, kmax=10.0, beta=2.0)
        g = _rgb(self.glaze)[None, None] * (per_tile * np.exp(self.glaze_var * flow))[..., None]
        alb = hf.lerp(np.broadcast_to(_rgb(self.pointing), (n, n, 3)), np.clip(g, 0, 1), top)
        spec = self.f0 * top
        rough = hf.lerp(0.8, self.alpha, top)
        return Surface(h, albedo=np.clip(alb, 0, 1), specular=spec[..., None],
                       roughness=np.stack([rough, rough], -1), ambient=self.ambient)


@dataclass(frozen=True)
class LacqueredWood(Recipe):
    """Lacquered wood.  *wood_dark* echoes the paper's dark lacquered wood (*wood d.*):
    smooth and glossy, its structure almost all in the albedo (growth rings and
    pores) with a barely raised grain; *wood_light* the validation set's light one."""

    rings: int = 9
    early: tuple = (0.13, 0.06, 0.026)
    late: tuple = (0.025, 0.011, 0.005)
    pore_amp: float = 0.35
    relief: float = 0.0008
    f0: float = 0.045
    alpha: float = 0.25
    ambient: float = 0.03

    def surface(self, n, rng):
        g = hf.grain_rings(n, rng, self.rings, axis=0)
        pores = hf.spectral_noise(n, rng, kmax=4.5, kmin=1.0, beta=0.5, stretch=(1.0, 10.0))
        pores = hf.smoothstep(1.0, 2.5, pores)          # sparse dark streaks
        alb = hf.lerp(_rgb(self.early), _rgb(self.late), g)
        alb = alb * (1.0 - self.pore_amp * pores)[..., None]
        h = self.relief * (g - 0.5 * pores)
        return Surface(h, albedo=np.clip(alb, 0, 1), specular=self.f0,
                       roughness=(self.alpha, self.alpha * 1.3), tangent_angle=0.0,
                       ambient=self.ambient)


@dataclass(frozen=True)
class Knitted(Recipe):
    """Knitted wool (paper: *wool*): stockinette 'V' stitches of thick, fuzzy,
    translucent yarn; *pulli* (validation set) is a coarser, rougher, deeper knit."""

    cols: int = 6
    rows: int = 8
    depth: float = 0.012
    fuzz: float = 0.0008
    albedo: tuple = (0.55, 0.42, 0.15)
    gap_dark: float = 0.1
    f0: float = 0.0
    alpha: float = 0.6
    ambient: float = 0.2

    def surface(self, n, rng):
        k, ang = hf.knit(n, self.cols, self.rows)
        fibres = hf.spectral_noise(n, rng, kmax=48.0, kmin=12.0, beta=1.0)
        h = self.depth * k + self.fuzz * fibres
        alb = _tint(self.albedo, n, rng, 0.1, kmax=20.0) * (1.0 - self.gap_dark * (1.0 - k))[..., None]
        return Surface(h, albedo=np.clip(alb, 0, 1), specular=self.f0,
                       roughness=(self.alpha, self.alpha), tangent_angle=ang, ambient=self.ambient)


# --- the validation set's others -----------------------------------------------------------

@dataclass(frozen=True)
class Wallpaper(Recipe):
    """Wallpaper (validation set): a colourful printed pattern on paper with a
    shallow embossed relief; its σ3 comes from colour more than from structure
    (the paper's Section 8 notes exactly this)."""

    motifs: int = 3
    relief: float = 0.004
    colours: tuple = ((0.60, 0.52, 0.35), (0.10, 0.25, 0.45), (0.55, 0.12, 0.10))
    f0: float = 0.03
    alpha: float = 0.5
    ambient: float = 0.1

    def surface(self, n, rng):
        x, y = hf.grid(n)
        k = self.motifs
        # a periodic ornament: a lattice of rosettes
        a = (np.cos(2 * np.pi * k * x) + np.cos(2 * np.pi * k * y)) / 2
        b = np.cos(2 * np.pi * k * (x + y)) * np.cos(2 * np.pi * k * (x - y))
        orn = np.clip(0.6 * a + 0.4 * b, -1, 1)
        paper = hf.spectral_noise(n, rng, kmax=48.0, kmin=16.0, beta=1.0)
        h = self.relief * hf.smoothstep(0.1, 0.5, orn) + 0.0004 * paper
        c0, c1, c2 = (_rgb(c) for c in self.colours)
        m1 = hf.smoothstep(0.15, 0.3, orn)[..., None]
        m2 = hf.smoothstep(0.4, 0.55, -orn)[..., None]
        alb = c0 * (1 - m1) + c1 * m1
        alb = alb * (1 - m2) + c2 * m2
        alb = alb * (1.0 + 0.05 * paper)[..., None]
        return Surface(h, albedo=np.clip(alb, 0, 1), specular=self.f0,
                       roughness=(self.alpha, self.alpha), ambient=self.ambient)


#: Every recipe by name.  Names are fixed: configs and other modules use them.
RECIPES: dict[str, Recipe] = {r.name: r for r in (
    BrushedProfile(name="alu", echoes="alu (aluminium profile), Table 1"),
    Corduroy(name="corduroy", echoes="corduroy (corduroy fabric), Table 1"),
    Woven(name="fabric_dark", echoes="fabric d. (dark cushion fabric), Table 1"),
    Leather(name="leather_dark", echoes="leather d. (artificial dark leather), Table 1"),
    Leather(name="leather_light", echoes="leather l. (artificial light leather), Table 1",
            albedo=(0.55, 0.45, 0.33), f0=0.05, alpha=0.12, mottle=0.05, crease_dark=0.06,
            crease_depth=0.0017),
    GlazedTiles(name="impalla", echoes="impalla (glazed tile with white pointing), Table 1"),
    LacqueredWood(name="wood_dark", echoes="wood d. (dark lacquered wood), Table 1"),
    Knitted(name="wool", echoes="wool (knitted wool), Table 1"),
    # validation set (Section 8)
    Woven(name="fabric_light", echoes="fabric l. (light fabric), Section 8",
          threads=16, twill=1, depth=0.014, albedo=(0.62, 0.6, 0.54), thread_var=0.12,
          alpha=0.6, ambient=0.3),
    Leather(name="leather_real", echoes="leather r. (real light leather), Section 8",
            cells=12, crease_depth=0.006, crease_width=0.18, bump_amp=0.002, irregular=0.6,
            albedo=(0.45, 0.3, 0.18), mottle=0.2, crease_dark=0.3, alpha=0.45, ambient=0.1),
    Woven(name="proposte", echoes="proposte (cushion fabric), Section 8",
          threads=10, twill=3, depth=0.03, albedo=(0.32, 0.07, 0.06), albedo2=(0.5, 0.42, 0.3),
          pattern_stripes=4, thread_var=0.15, alpha=0.5, ambient=0.2),
    Knitted(name="pulli", echoes="pulli (knitted wool), Section 8",
            cols=4, rows=5, depth=0.07, fuzz=0.006, albedo=(0.25, 0.3, 0.48), gap_dark=0.6,
            ambient=0.45),
    Wallpaper(name="wallpaper", echoes="wallpaper, Section 8"),
    LacqueredWood(name="wood_light", echoes="wood l. (light lacquered wood), Section 8",
                  early=(0.55, 0.36, 0.2), late=(0.36, 0.2, 0.1), alpha=0.09, rings=7),
)}

#: The paper's eight samples (Table 1), in its order.
PAPER_SET = ("alu", "corduroy", "fabric_dark", "leather_dark", "leather_light", "impalla",
             "wood_dark", "wool")
#: The six samples of the paper's validation experiment (Section 8).
VALIDATION_SET = ("fabric_light", "leather_real", "proposte", "pulli", "wallpaper", "wood_light")
