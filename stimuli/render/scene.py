"""Scenes of Section 6: an object, a camera and an illumination.

A :class:`SceneSpec` is a small frozen description (hashable, so geometry and
stimuli are cached by it); :func:`build` turns it into the Mitsuba scene and the
:class:`Lights` the renderers sum over.

Illuminations
    ``point``: one point light slightly above the view direction (the camera
    orbited up by ``point_light_elevation`` degrees, same distance), on a dark
    grey background; its intensity gives irradiance 1 at the object's centre.
    Any other name: an environment map (procedural ``interior_windows`` /
    ``sky_grass`` or an ``.hdr``/``.exr`` file, see :func:`stimuli.scenes.envmap.get_envmap`)
    approximated by ``n_lights`` directional lights by median cut (Debevec 2005,
    :mod:`stimuli.scenes.lights`) and visible behind the object.

Camera
    On the +z side of the object looking at its centre, orbited up by the
    object's elevation (:data:`CAMERA_ELEVATION`: the tablecloth is seen from
    above, as a table is), y up.  The field of view makes the object's bounding
    sphere (radius 1) span ``object_fraction`` of the image width, so that at the
    configured display geometry the object subtends about the paper's 9°.
"""
from __future__ import annotations

import hashlib
import json
import math
from dataclasses import asdict, dataclass
from functools import lru_cache

import numpy as np

from stimuli.scenes import lights as envlights
from stimuli.scenes import envmap
from stimuli.scenes import objects
from stimuli.variant import mitsuba

#: Objects by config name.
OBJECTS = ("sphere", "tablecloth", "bunny")

#: Camera elevation per object, degrees above the horizontal.
CAMERA_ELEVATION = {"sphere": 0.0, "bunny": 10.0, "tablecloth": 35.0}

#: The paper's two environments by their stand-in procedural maps (Section 6:
#: "grace" is an interior with windows, "grassplain" an outdoor sky over grass).
DEFAULT_ILLUMINATIONS = {"grace": "interior_windows", "grassplain": "sky_grass"}


@dataclass(frozen=True)
class SceneSpec:
    """Everything that fixes a scene's geometry pass (not the material)."""

    object: str
    illumination: str
    #: Environment map spec (procedural name or file path); None for ``point``.
    envmap: str | None = None
    width: int = 800
    height: int = 800
    #: Sub-pixels per pixel side (2 → 2×2 stratified samples, box filter).
    supersample: int = 2
    uv_scale: float = objects.DEFAULT_UV_SCALE
    object_fraction: float = 0.7
    camera_distance: float = 4.0
    point_light_elevation: float = 8.0
    n_lights: int = envlights.DEFAULT_LIGHTS
    env_height: int = 128
    #: Mesh resolution (tests use coarse meshes).
    mesh_detail: int = 1

    def key(self) -> str:
        """A short stable hash of the spec (plus the envmap file's bytes, if any)."""
        d = asdict(self)
        if self.envmap and self.envmap not in envmap.PROCEDURAL:
            with open(self.envmap, "rb") as f:
                d["envmap_sha256"] = hashlib.sha256(f.read()).hexdigest()
        return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]

    @property
    def name(self) -> str:
        return f"{self.object}-{self.illumination}"


@dataclass(frozen=True)
class Lights:
    """What the shading sums over.

    ``kind == "directional"``: ``vectors`` are unit world directions towards each
    light and ``values`` their RGB irradiance E⊥ (on a plane facing the light).
    ``kind == "point"``: ``vectors`` are positions and ``values`` RGB intensities
    (E⊥ = I / r²).
    """

    kind: str
    vectors: np.ndarray
    values: np.ndarray

    def __len__(self) -> int:
        return len(self.vectors)

    def mitsuba_emitters(self) -> dict:
        if self.kind == "point":
            return {f"light{i:03d}": {"type": "point", "position": [float(c) for c in p],
                                      "intensity": {"type": "rgb", "value": [float(c) for c in e]}}
                    for i, (p, e) in enumerate(zip(self.vectors, self.values))}
        return {f"light{i:03d}": {"type": "directional", "direction": [float(-c) for c in d],
                                  "irradiance": {"type": "rgb", "value": [float(c) for c in e]}}
                for i, (d, e) in enumerate(zip(self.vectors, self.values))}


def _orbit(elevation_deg: float, distance: float) -> np.ndarray:
    e = math.radians(elevation_deg)
    return np.array([0.0, math.sin(e), math.cos(e)]) * distance


def camera_position(spec: SceneSpec) -> np.ndarray:
    return _orbit(CAMERA_ELEVATION.get(spec.object, 0.0), spec.camera_distance)


def fov_degrees(spec: SceneSpec) -> float:
    """Horizontal field of view making the unit bounding sphere span
    ``object_fraction`` of the width (its silhouette's half-angle is asin(1/D))."""
    half = math.asin(1.0 / spec.camera_distance)
    return math.degrees(2 * math.atan(math.tan(half) / spec.object_fraction))


@lru_cache(maxsize=8)
def mesh_of(name: str, uv_scale: float, detail: int = 1) -> objects.Mesh:
    if name == "sphere":
        return objects.sphere(n_theta=32 * detail, n_phi=64 * detail, uv_scale=uv_scale)
    if name == "tablecloth":
        return objects.tablecloth(resolution=48 * detail, uv_scale=uv_scale)
    if name == "bunny":
        return objects.bunny(uv_scale=uv_scale)
    raise ValueError(f"unknown object {name!r}; expected one of {', '.join(OBJECTS)}")


@lru_cache(maxsize=8)
def environment(spec_envmap: str, height: int) -> np.ndarray:
    return envmap.get_envmap(spec_envmap, height)


def lights_of(spec: SceneSpec, n_lights: int | None = None) -> Lights:
    """The light set of ``spec`` (``n_lights`` overrides the spec's count)."""
    if spec.illumination == "point" or spec.envmap is None:
        pos = _orbit(CAMERA_ELEVATION.get(spec.object, 0.0) + spec.point_light_elevation,
                     spec.camera_distance)
        intensity = np.full((1, 3), float(np.dot(pos, pos)))   # E⊥ = 1 at the origin
        return Lights("point", pos[None], intensity)
    env = environment(spec.envmap, spec.env_height)
    lights = envlights.median_cut(env, n_lights or spec.n_lights)
    return Lights("directional", lights.directions, lights.power)


def sensor_dict(spec: SceneSpec) -> dict:
    import mitsuba as mi
    return {
        "type": "perspective",
        "fov": fov_degrees(spec),
        "fov_axis": "x",
        "to_world": mi.ScalarTransform4f().look_at(origin=[float(c) for c in camera_position(spec)],
                                                   target=[0.0, 0.0, 0.0], up=[0.0, 1.0, 0.0]),
        "film": {"type": "hdrfilm", "width": spec.width, "height": spec.height,
                 "rfilter": {"type": "box"}, "pixel_format": "rgb"},
        "sampler": {"type": "independent", "sample_count": 1},
    }


def build(spec: SceneSpec, bsdf: dict | None = None, emitters: dict | None = None,
          with_envmap: bool = True):
    """The Mitsuba scene of ``spec``.

    ``bsdf``: the object's BSDF dict (default: diffuse, for the geometry pass);
    ``emitters``: extra emitter dicts (the renderers' lights); ``with_envmap``:
    add the environment map as Mitsuba's ``envmap`` emitter (it is what is seen
    behind the object, and the full-map reference lighting).
    """
    mi, dr = mitsuba()
    mesh = mesh_of(spec.object, spec.uv_scale, spec.mesh_detail)
    props = mi.Properties()
    props["bsdf"] = mi.load_dict(bsdf or {"type": "diffuse"})
    d = {"type": "scene", "sensor": sensor_dict(spec),
         "object": objects.to_mitsuba(mesh, props=props)}
    if with_envmap and spec.envmap is not None and spec.illumination != "point":
        d["environment"] = {"type": "envmap",
                            "bitmap": mi.Bitmap(environment(spec.envmap, spec.env_height).astype(np.float32))}
    d.update(emitters or {})
    return mi.load_dict(d)
