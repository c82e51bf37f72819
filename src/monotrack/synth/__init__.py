"""Synthetic pedalling sequences with exact ground truth (``monotrack synth``).

Owns the scenes (:class:`PedalScene`: a two-link model driven by a crank, its camera;
:class:`CyclistScene`: a lower-body model pedalling a :class:`BicycleGeometry` bicycle), the
surface texture (:class:`SolidTexture`), image formation (texture, shading, blur, noise) and the
sequence writer (:func:`write_sequence`: video or PNG frames, ``truth.csv``, ``init.json``,
``camera.json``, ``meta.json``, a copy of the model). Rendering itself is
:mod:`monotrack.render`.
"""
from monotrack.synth._bicycle import BICYCLE_ALBEDO, BicycleGeometry, bicycle_meshes
from monotrack.synth._cyclist import CadenceProfile, CyclistParams, CyclistScene
from monotrack.synth._cyclist_render import CyclistSynthesizer, cyclist_camera
from monotrack.synth._scenes import (
    LEG_VIEWS,
    SCENES,
    PedalScene,
    SceneParams,
    cycling_camera,
    make_scene,
)
from monotrack.synth._sequence import (
    CAMERA_PRESETS,
    CLOTHING,
    OUTPUTS,
    SYNTH_SCENES,
    SynthConfig,
    Synthesizer,
    camera_preset_fields,
    default_model_path,
    make_synthesizer,
    write_sequence,
)
from monotrack.synth._rig import parse_rig_views, write_rig_sequence
from monotrack.synth._texture import SolidTexture

__all__ = [
    "BICYCLE_ALBEDO",
    "CAMERA_PRESETS",
    "CLOTHING",
    "LEG_VIEWS",
    "OUTPUTS",
    "SCENES",
    "SYNTH_SCENES",
    "BicycleGeometry",
    "CadenceProfile",
    "CyclistParams",
    "CyclistScene",
    "CyclistSynthesizer",
    "PedalScene",
    "SceneParams",
    "SolidTexture",
    "SynthConfig",
    "Synthesizer",
    "bicycle_meshes",
    "camera_preset_fields",
    "cycling_camera",
    "cyclist_camera",
    "default_model_path",
    "make_scene",
    "make_synthesizer",
    "parse_rig_views",
    "write_rig_sequence",
    "write_sequence",
]
