"""Body segment inertial parameters: de Leva 1996, Dempster via Winter, or the model's meshes.

Tables (fractions; lengths as fractions of the segment length, centre of mass measured from the
proximal end, radii of gyration about the centre of mass):

* de Leva P. (1996) Adjustments to Zatsiorsky-Seluyanov's segment inertia parameters.
  J Biomech 29(9):1223-1230, Table 4 (endpoints at joint centres: thigh HJC-KJC, shank KJC-AJC);
  cross-checked against BMClab/BMC ``data/BSP_ZdeLeva.txt`` and the Visual3D wiki page
  "Adjusted Zatsiorsky-Seluyanov's segment inertia parameters".
* Dempster W.T. (1955) via Winter D.A. (2009) Biomechanics and Motor Control of Human Movement,
  4th ed., Table 4.1 (thigh greater trochanter-knee, leg knee-medial malleolus; densities from
  the same table); cross-checked against BMClab/BMC ``data/BSP_DempsterWinter.txt``.

Axes. de Leva gives three radii: "sagittal", "transverse", "longitudinal". We follow Visual3D's
reading (its IXX / IYY / IZZ with X medio-lateral, Y anterior, Z longitudinal): the sagittal
radius is about the medio-lateral axis (rotation in the sagittal plane, flexion), the
transverse radius about the antero-posterior axis, the longitudinal radius about the long axis.
Dempster/Winter gives one radius (sagittal plane) only: we use it about both transverse axes
and take the longitudinal radius from de Leva for the given sex (documented hybrid; the
longitudinal term is small in pedalling).

Segment frame (rest model frame): long axis from the distal to the proximal landmark; the
medio-lateral axis is the model's +y made orthogonal to it; antero-posterior = ML x long (the
model's +x for the leg). The inertia tensor is returned about the centre of mass with the axes
of the rest model frame, so that it moves with the part's transform.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from monotrack.errors import InputError

__all__ = [
    "DELEVA_1996",
    "DEMPSTER_WINTER",
    "BODY_SEGMENTS",
    "LEG_SEGMENTS",
    "SegmentInertia",
    "SegmentSpec",
    "WINTER_DENSITY",
    "model_limbs",
    "model_segments",
    "segment_inertias",
]

#: de Leva 1996 Table 4: per segment, per sex: mass fraction, CoM from proximal, r_sag, r_trans,
#: r_long (fractions of the segment length).
DELEVA_1996 = {
    "thigh": {"female": (0.1478, 0.3612, 0.369, 0.364, 0.162),
              "male": (0.1416, 0.4095, 0.329, 0.329, 0.149)},
    "shank": {"female": (0.0481, 0.4352, 0.267, 0.263, 0.092),
              "male": (0.0433, 0.4395, 0.251, 0.246, 0.102)},
    # foot: heel -> toe tip (its "long" radius is about the heel-toe axis)
    "foot": {"female": (0.0129, 0.4014, 0.299, 0.279, 0.139),
             "male": (0.0137, 0.4415, 0.257, 0.245, 0.124)},
}

#: Dempster via Winter 2009 Table 4.1: mass fraction, CoM from proximal, r_g about the CoM,
#: r_g about the proximal end, r_g about the distal end.
DEMPSTER_WINTER = {
    "thigh": (0.100, 0.433, 0.323, 0.540, 0.653),
    "shank": (0.0465, 0.433, 0.302, 0.528, 0.643),
}

#: Segment densities, kg/m^3 (Dempster via Winter 2009 Table 4.1: thigh 1.05, leg 1.09,
#: foot 1.10, pelvis 1.01 g/cm^3).
WINTER_DENSITY = {"thigh": 1050.0, "shank": 1090.0, "foot": 1100.0, "pelvis": 1010.0}

SEXES = ("female", "male")
TABLES = ("deleva", "dempster", "mesh")


@dataclass(frozen=True)
class SegmentSpec:
    """How a model part maps onto a table segment.

    Attributes
    ----------
    part : str
        The model part.
    kind : str
        The table segment (``"thigh"`` or ``"shank"``).
    proximal, distal : str
        Landmark names of the segment's endpoints (their distance is the segment length).
    """

    part: str
    kind: str
    proximal: str
    distal: str


#: The leg model's segments (``data/models/leg``): thigh hip -> knee, shank knee -> ankle.
LEG_SEGMENTS = (SegmentSpec("thigh", "thigh", "hip_center", "knee_center"),
                SegmentSpec("shank", "shank", "knee_center", "ankle_center"))

#: A lower-body model's segments per side (``monotrack model build-body``: parts and landmarks
#: with the side's suffix): thigh hip -> knee, shank knee -> ankle, foot heel -> toe tip (de
#: Leva's endpoints). The pelvis is not one: de Leva's lower trunk is measured from the
#: omphalion, which the model does not mark; ``table="mesh"`` gives it from its mesh.
BODY_SEGMENTS = {suffix: (SegmentSpec(f"thigh{suffix}", "thigh", f"hip_center{suffix}",
                                      f"knee_center{suffix}"),
                          SegmentSpec(f"shank{suffix}", "shank", f"knee_center{suffix}",
                                      f"ankle_center{suffix}"),
                          SegmentSpec(f"foot{suffix}", "foot", f"heel{suffix}", f"toe{suffix}"))
                 for suffix in ("_r", "_l")}


def model_segments(model) -> tuple[SegmentSpec, ...]:
    """The table segments of a model: :data:`LEG_SEGMENTS` for the leg (parts ``thigh`` and
    ``shank``), else those of :data:`BODY_SEGMENTS` whose part the model has (the lower body:
    right then left, thigh, shank, foot). Empty for any other model (``table="mesh"``)."""
    if {"thigh", "shank"} <= set(model.part_names):
        return LEG_SEGMENTS
    return tuple(spec for suffix in ("_r", "_l") for spec in BODY_SEGMENTS[suffix]
                 if spec.part in model.part_names)


def model_limbs(model, parts=None) -> list[list[str]] | None:
    """The groups of segments that exchange energy within a limb (the internal work's
    Willems, Cavagna & Heglund 1995 rule): one per side of a lower-body model (parts ending in
    ``_r`` / ``_l``), restricted to ``parts``; None (one limb: all segments) for other models."""
    names = list(model.part_names if parts is None else parts)
    groups = [[p for p in names if p.endswith(suffix)] for suffix in ("_r", "_l")]
    groups = [g for g in groups if g]
    rest = [p for p in names if not p.endswith(("_r", "_l"))]
    if not groups:
        return None
    return groups + ([rest] if rest else [])


@dataclass
class SegmentInertia:
    """Inertial parameters of one rigid part.

    Attributes
    ----------
    part : str
    mass : float
        kg.
    com_model : ndarray, shape (3,)
        Centre of mass in the rest model frame, metres.
    inertia_model : ndarray, shape (3, 3)
        Inertia tensor about the centre of mass, axes of the rest model frame, kg m^2.
    length : float or None
        Segment length used for scaling (m); None for mesh-derived parameters.
    source : str
        Which table or mesh the values come from.
    """

    part: str
    mass: float
    com_model: np.ndarray
    inertia_model: np.ndarray
    length: float | None
    source: str


def segment_frame(proximal: np.ndarray, distal: np.ndarray) -> np.ndarray:
    """Segment axes (columns AP, ML, long) in the rest model frame, shape (3, 3).

    The long axis points from ``distal`` to ``proximal``; ML is the model's +y made orthogonal
    to it (the model's +x is used instead if +y is nearly parallel to the long axis).
    """
    long = proximal - distal
    long = long / np.linalg.norm(long)
    ref = np.array([0.0, 1.0, 0.0])
    if abs(ref @ long) > 0.99:
        ref = np.array([1.0, 0.0, 0.0])
    ml = ref - (ref @ long) * long
    ml /= np.linalg.norm(ml)
    ap = np.cross(ml, long)
    return np.column_stack([ap, ml, long])


def _check_sex(sex):
    if sex not in SEXES:
        raise InputError(f"expected one of {SEXES}, got {sex!r}", None, "sex")
    return sex


def _check_mass(body_mass):
    if body_mass is None:
        raise InputError("the table scales by body mass: give it in kg", None, "body_mass")
    m = float(body_mass)
    if not (math.isfinite(m) and 0 < m < 1000):
        raise InputError(f"expected a body mass in kg (0 < m < 1000), got {body_mass!r}", None,
                         "body_mass")
    return m


def _landmark(model, name: str, spec: SegmentSpec) -> np.ndarray:
    if name not in model.landmarks:
        raise InputError(f"segment {spec.part!r} needs landmark {name!r}; the model has "
                         f"{sorted(model.landmarks)} (use --table mesh for a model without "
                         "joint-centre landmarks)", None, "landmarks")
    lm = model.landmarks[name]
    # the landmark's rest position in the model frame (landmarks are rest model-frame points)
    return np.asarray(lm.point, dtype=float)


def segment_inertias(model, table: str = "deleva", *, body_mass: float | None = None,
                     sex: str | None = None, density: float | None = None,
                     segments: tuple[SegmentSpec, ...] | None = None
                     ) -> dict[str, SegmentInertia]:
    """Inertial parameters of each modelled segment.

    Parameters
    ----------
    model : ArticulatedModel
    table : {"deleva", "dempster", "mesh"}
        ``deleva``: de Leva 1996 (sex-specific); ``dempster``: Dempster via Winter 2009
        (unisex; longitudinal radius from de Leva); ``mesh``: each part's closed mesh as a solid
        of uniform density (trimesh mass properties).
    body_mass : float
        kg; required by the tables (segment mass = fraction x body mass), unused by ``mesh``.
    sex : {"female", "male"}
        Required by the tables.
    density : float, optional
        kg/m^3 for ``mesh``. Default: Winter's segment densities (:data:`WINTER_DENSITY`) for
        the segments in ``segments`` and a part named ``pelvis``; other parts need an explicit
        density.
    segments : tuple of SegmentSpec, optional
        Part -> table segment mapping. Default :func:`model_segments` (the leg's, or a lower
        body's thighs, shanks and feet).

    Returns
    -------
    dict of str to SegmentInertia
        Keyed by part name, in ``segments`` order (tables) or ``model.part_names`` order (mesh).

    Raises
    ------
    InputError
        Unknown table or sex, missing body mass, a part or landmark the mapping needs that the
        model lacks, a mesh with no positive volume.
    """
    if table not in TABLES:
        raise InputError(f"expected one of {TABLES}, got {table!r}", None, "table")
    specs = model_segments(model) if segments is None else tuple(segments)
    if table == "mesh":
        return _mesh_inertias(model, density, specs)
    body_mass = _check_mass(body_mass)
    sex = _check_sex(sex)
    out = {}
    if not specs:
        raise InputError(f"the {table} table knows thighs, shanks and feet; the model has "
                         f"{model.part_names} (use --table mesh for other models)", None, "parts")
    for spec in specs:
        if spec.part not in model.parts:
            raise InputError(f"the {table} table needs part {spec.part!r}; the model has "
                             f"{model.part_names} (use --table mesh for other models)", None,
                             "parts")
        if spec.kind not in DELEVA_1996:
            raise InputError(f"no table entry for segment kind {spec.kind!r}", None, "segments")
        p = _landmark(model, spec.proximal, spec)
        d = _landmark(model, spec.distal, spec)
        length = float(np.linalg.norm(d - p))
        if not length > 0:
            raise InputError(f"landmarks {spec.proximal!r} and {spec.distal!r} coincide", None,
                             "landmarks")
        if table == "deleva":
            frac, com, r_sag, r_trans, r_long = DELEVA_1996[spec.kind][sex]
            source = f"de Leva 1996 ({sex})"
        else:
            if spec.kind not in DEMPSTER_WINTER:  # Dempster's foot: malleolus -> 2nd MT head
                raise InputError(f"the dempster table has no {spec.kind} between de Leva's "
                                 f"endpoints ({spec.proximal} -> {spec.distal}): use deleva or "
                                 "mesh", None, "table")
            frac, com, r_cm, _, _ = DEMPSTER_WINTER[spec.kind]
            r_sag = r_trans = r_cm
            r_long = DELEVA_1996[spec.kind][sex][4]
            source = f"Dempster via Winter 2009 (r_long: de Leva 1996 {sex})"
        m = frac * body_mass
        axes = segment_frame(p, d)  # columns AP, ML, long
        principal = m * (length * np.array([r_trans, r_sag, r_long])) ** 2
        inertia = axes @ np.diag(principal) @ axes.T
        out[spec.part] = SegmentInertia(spec.part, m, p + com * (d - p), inertia, length, source)
    return out


def _mesh_inertias(model, density, specs) -> dict[str, SegmentInertia]:
    kinds = {s.part: s.kind for s in specs}
    if density is not None:
        density = float(density)
        if not (math.isfinite(density) and density > 0):
            raise InputError(f"expected a positive density in kg/m^3, got {density!r}", None,
                             "density")
    out = {}
    for name in model.part_names:
        rho = density
        if rho is None:
            kind = kinds.get(name, name)  # a part named for its kind: the pelvis
            if kind not in WINTER_DENSITY:
                raise InputError(f"no default tissue density for part {name!r}: give one in "
                                 "kg/m^3", None, "density")
            rho = WINTER_DENSITY[kind]
        mesh = model.parts[name].mesh.copy()
        mesh.density = rho
        mass = float(mesh.mass)
        if not (math.isfinite(mass) and mass > 0):
            raise InputError(f"the mesh of part {name!r} has no positive volume (open or "
                             "inside-out mesh)", None, f"parts.{name}.mesh")
        # trimesh: moment_inertia is about the centre of mass, axes of the mesh frame
        out[name] = SegmentInertia(name, mass, np.array(mesh.center_mass, dtype=float),
                                   np.array(mesh.moment_inertia, dtype=float), None,
                                   f"mesh, density {rho:g} kg/m^3")
    return out
