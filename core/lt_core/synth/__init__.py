"""Synthetic multi-camera training data: real CMU motion rendered as a body of shaded volumes.

``body`` builds the person from the 17 joints of a frame, ``render`` ray casts it through the
camera models (lens distortion included; its parts: ``primitives``, ``shading``, ``raygrid``,
``backdrop``, ``postprocess``), ``rigs`` gives the Human3.6M rig and random calibrated rigs,
``poses`` mirrors and perturbs captured poses for diversity, ``scene`` draws lights, floors,
occluders and camera effects, and ``generate`` writes the datasets a ``SynthConfig`` describes
in the Human3.6M-as-prepared format (CLI: ``lt-synth``).
"""

from .body import Appearance, BodyShape, body_items, random_appearance, random_body_shape
from .config import SynthConfig
from .generate import GenerateSummary, check_motions, generate_dataset
from .poses import mirror_pose, perturb_pose
from .render import Floor, Item, Light, Material, NoiseField, ViewRender, ViewRenderer, finish_image
from .rigs import Rig, h36m_rig, random_lens, random_rig

__all__ = [
    "Appearance",
    "BodyShape",
    "Floor",
    "GenerateSummary",
    "Item",
    "Light",
    "Material",
    "NoiseField",
    "Rig",
    "SynthConfig",
    "ViewRender",
    "ViewRenderer",
    "body_items",
    "check_motions",
    "finish_image",
    "generate_dataset",
    "mirror_pose",
    "perturb_pose",
    "h36m_rig",
    "random_appearance",
    "random_body_shape",
    "random_lens",
    "random_rig",
]
