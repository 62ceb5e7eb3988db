"""Synthetic multi-camera training data: real CMU motion rendered as a body of shaded volumes.

``body`` builds the person from the 17 joints of a frame, ``render`` ray casts it through the
camera models (lens distortion included; its parts: ``primitives``, ``shading``, ``raygrid``,
``backdrop``, ``postprocess``), ``rigs`` gives the Human3.6M rig and random calibrated rigs,
``poses`` mirrors and perturbs captured poses for diversity, ``scene`` draws lights, floors,
occluders and camera effects, ``people`` places several people in one scene, and ``generate``
writes the datasets a ``SynthConfig`` describes in the Human3.6M-as-prepared format (CLI:
``lt-synth``), with the per-person ground truth of multi-person scenes in ``people_file``
(``load_people``), and ``alone`` renders each person of such a scene alone (``render_alone``,
``lt-synth --alone-of``).
"""

from .alone import render_alone
from .body import Appearance, BodyShape, body_items, random_appearance, random_body_shape
from .config import SynthConfig
from .generate import GenerateSummary, check_motions, generate_dataset
from .people import Placement, place_people
from .people_file import PEOPLE_FILENAME, PeopleLabels, load_people
from .poses import mirror_pose, perturb_pose
from .render import Floor, Item, Light, Material, NoiseField, ViewRender, ViewRenderer, finish_image
from .rigs import Rig, h36m_rig, random_lens, random_rig

__all__ = [
    "PEOPLE_FILENAME",
    "Appearance",
    "BodyShape",
    "Floor",
    "GenerateSummary",
    "Item",
    "Light",
    "Material",
    "NoiseField",
    "PeopleLabels",
    "Placement",
    "Rig",
    "SynthConfig",
    "ViewRender",
    "ViewRenderer",
    "body_items",
    "check_motions",
    "finish_image",
    "generate_dataset",
    "load_people",
    "mirror_pose",
    "perturb_pose",
    "place_people",
    "h36m_rig",
    "random_appearance",
    "random_body_shape",
    "random_lens",
    "random_rig",
    "render_alone",
]
