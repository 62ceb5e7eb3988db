"""Each person of a multi-person synthetic dataset rendered alone: the reference of "the same
person without the others".

``render_alone(source, out)`` reads the source dataset's manifest (``lt-synth.json``), rebuilds
its ``SynthConfig`` and renders it once per person with ``generate_dataset(..., alone=id)``: the
same draws, so the same rigs, backdrops, floor, light, occluders, camera effects and noise, and
the person's own body, clothing, placement and motion, with every other person removed. Each
person goes to a dataset folder of its own, ``<out>/person<id>/``, in the layout of the source
(same subjects, cameras, frame numbers, image paths; see ``generate``): its labels file holds the
person, its people file (``load_people``) has the source's P columns with only that person
present. Where the others hid the person in the source, its pixels are seen here; elsewhere the
images are the source's (up to the JPEG blocks the others touched).

The rebuilt dataset's manifest must equal the source's but for its ``"alone"`` key (same
settings, same people): a renderer that changed since the source was written, or a source not
written by ``lt-synth``, raises instead of giving a reference that is not one.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from .config import SynthConfig
from .generate import MANIFEST_NAME, GenerateSummary, generate_dataset

__all__ = ["ALONE_DIR_PREFIX", "alone_dirs", "config_from_manifest", "render_alone"]

ALONE_DIR_PREFIX = "person"  # <out>/person<id>/: person <id> of the source alone


def _read_manifest(dataset) -> dict:
    path = Path(os.fspath(dataset)) / MANIFEST_NAME
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no lt-synth manifest (not a dataset written by lt-synth)")
    return json.loads(path.read_text(encoding="utf-8"))


def _range(lo_hi: list, single_as_int: bool = True):
    lo, hi = (int(v) for v in lo_hi)
    return lo if lo == hi and single_as_int else (lo, hi)


def config_from_manifest(manifest: dict, undistorted_copies: bool = False) -> SynthConfig:
    """The ``SynthConfig`` that wrote a dataset, from its manifest (``generate._manifest``).

    ``frames`` is the manifest's frames per sequence (a config of the whole motion gives the same
    windows with it); ``undistorted_copies`` is not in the manifest: pass it.
    """
    rig = manifest["rig"]
    size = manifest["image_size"]
    lone = manifest["num_people"] == [1, 1]
    has_people = any("people" in subject for subject in manifest["subjects"].values())
    return SynthConfig(
        motion=manifest["motion"],
        frames=int(manifest["frames_per_sequence"]),
        rate_hz=float(manifest["rate_hz"]),
        every_nth=int(manifest["every_nth"]),
        rig=rig,
        num_rigs=len(manifest["subjects"]),
        num_cameras=None if rig == "h36m" else _range(manifest["num_cameras"]),
        seed=int(manifest["seed"]),
        image_size=tuple(size) if isinstance(size, list) else size,
        occluder_prob=float(manifest["occluder_prob"]),
        floor_prob=float(manifest["floor_prob"]),
        lens_pool=manifest["lens_pool"],
        jpeg_quality=int(manifest["jpeg_quality"]),
        undistorted_copies=bool(undistorted_copies),
        mirror_prob=float(manifest["mirror_prob"]),
        pose_jitter_deg=float(manifest["pose_jitter_deg"]),
        # 1 and (1, 1) have the same [1, 1]: only (1, 1) (a people file) records the people.
        num_people=_range(manifest["num_people"], single_as_int=not (lone and has_people)),
        paths=manifest["paths"],
    )


def alone_dirs(out_dir) -> dict[int, Path]:
    """``{person id: dataset folder}`` of a ``render_alone`` output folder (or of one person's
    folder itself), read from the manifests' ``"alone"`` keys."""
    out = Path(os.fspath(out_dir))
    candidates = [out] if (out / MANIFEST_NAME).is_file() else sorted(out.glob(f"{ALONE_DIR_PREFIX}*"))
    found = {}
    for folder in candidates:
        if (folder / MANIFEST_NAME).is_file():
            person = _read_manifest(folder).get("alone")
            if person is not None:
                found[int(person)] = folder
    if not found:
        raise FileNotFoundError(f"{out}: no dataset of a person alone (render_alone's output) there")
    return dict(sorted(found.items()))


def render_alone(
    source_dir,
    out_dir,
    person_ids=None,
    *,
    overwrite: bool = False,
    progress: bool = True,
) -> dict[int, GenerateSummary]:
    """Render each person of the multi-person dataset ``source_dir`` alone (see the module notes).

    Args:
        source_dir: an ``lt-synth`` dataset of several people (its manifest and people file).
        out_dir: written: ``<out_dir>/person<id>/`` per person, each a dataset (created; must be
            empty unless ``overwrite``).
        person_ids: the ids to render (default: 1..P, every person of the people file).
        overwrite, progress: of ``generate_dataset``.
    Returns:
        ``{person id: GenerateSummary}``.
    Raises:
        ValueError: not a multi-person dataset, an id that is not one of its people, or the
            rendered manifest differs from the source's (not the same scene).
        FileNotFoundError: no manifest in ``source_dir``.
    """
    source = Path(os.fspath(source_dir))
    manifest = _read_manifest(source)
    if "alone" in manifest:
        raise ValueError(f"{source}: already person {manifest['alone']} alone")
    config = config_from_manifest(manifest, (source / _first_subject_action(manifest)).is_dir())
    if not config.multi_person:
        raise ValueError(f"{source}: a single-person dataset (num_people=1): nobody to take away")
    most = config.people_range[1]
    ids = list(range(1, most + 1)) if person_ids is None else [int(p) for p in person_ids]
    bad = [p for p in ids if not 1 <= p <= most]
    if bad or not ids or len(set(ids)) != len(ids):
        raise ValueError(f"person_ids must be distinct ids in 1..{most}, got {person_ids!r}")
    out = Path(os.fspath(out_dir))
    summaries = {}
    for person in ids:
        target = out / f"{ALONE_DIR_PREFIX}{person}"
        summaries[person] = generate_dataset(
            target, config, overwrite=overwrite, progress=progress, alone=person
        )
        written = _read_manifest(target)
        del written["alone"]
        if written != manifest:
            differing = sorted(k for k in set(written) | set(manifest) if written.get(k) != manifest.get(k))
            raise ValueError(
                f"{target}: the alone render is not the scene of {source} (manifest keys {differing} "
                "differ): the renderer or its settings changed since the source was written"
            )
    return summaries


def _first_subject_action(manifest: dict) -> str:
    """``<subject>/<motion>/imageSequence-undistorted`` of the first subject (exists when the
    source was written with undistorted copies)."""
    subject = next(iter(manifest["subjects"]))
    return f"{subject}/{manifest['motion']}/imageSequence-undistorted"
