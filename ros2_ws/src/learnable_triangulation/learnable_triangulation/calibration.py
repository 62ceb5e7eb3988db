"""The node's calibration bookkeeping: each camera's intrinsics from its latest valid CameraInfo
(raw images: K and D; ``rectified``: P), its extrinsics from ``rig_file`` and/or ``rig_topic``
(the latest rig wins) by camera name, and from both the ``lt_core`` Camera in the model's unit
that the ``CameraMonitor`` holds for the worker (None, with the problem, while it is unusable).

Units: rig files are read in their own unit, rig messages and CameraInfo in metres; every camera
is converted to the model's unit here, once, when it is built.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from sensor_msgs.msg import CameraInfo

from learnable_triangulation.conversions import camera_from_camera_info, rig_to_cameras
from learnable_triangulation.node_state import CameraMonitor, ConfigError, NodeSettings
from lt_msgs.msg import CameraRig

THROTTLE_S = 5.0  # seconds between repeats of one warning
RIG_GRACE_S = 5.0  # seconds a camera with camera_info may wait for its extrinsics before a warning


@dataclass(frozen=True)
class Extrinsics:
    """World-to-camera rotation (3, 3) and translation (3,) in ``unit``, and where they came from."""

    R: np.ndarray
    t: np.ndarray
    unit: str
    source: str  # "rig_file" | "rig_topic"


def load_rig_file(settings: NodeSettings, log) -> dict[str, Extrinsics]:
    """The extrinsics ``settings.rig_file`` gives the configured cameras ({} without a rig file).

    Raises:
        ConfigError: unreadable file, or cameras it lacks while there is no rig_topic either.
    """
    from lt_core.camera import load_rig

    if not settings.rig_file:
        return {}
    try:
        cameras = load_rig(settings.rig_file)
    except (OSError, ValueError) as exc:
        raise ConfigError([f"rig_file {settings.rig_file!r}: {exc}"]) from None
    by_name = {c.name: c for c in cameras}
    absent = [c for c in settings.cameras if c not in by_name]
    if absent and not settings.rig_topic:
        raise ConfigError(
            [
                f"rig_file {settings.rig_file!r} has no camera(s) {absent} (it has "
                f"{sorted(by_name)}) and rig_topic is '': no extrinsics for them"
            ]
        )
    if absent:
        log.warning(
            f"rig_file has no camera(s) {absent}: waiting for their extrinsics on {settings.rig_topic}"
        )
    return {
        name: Extrinsics(np.array(cam.R), np.array(cam.t), cam.unit, "rig_file")
        for name, cam in by_name.items()
        if name in settings.cameras
    }


def _info_key(msg: CameraInfo) -> tuple:
    """The calibration content of a CameraInfo (its header changes every frame, this rarely)."""
    roi = msg.roi
    return (
        msg.width,
        msg.height,
        msg.distortion_model,
        tuple(msg.d),
        tuple(msg.k),
        tuple(msg.r),
        tuple(msg.p),
        msg.binning_x,
        msg.binning_y,
        roi.x_offset,
        roi.y_offset,
        roi.width,
        roi.height,
    )


class CalibrationTracker:
    """Builds each camera's Camera from its CameraInfo and extrinsics as they arrive (executor
    thread) and hands it to ``monitor``; logs what changes (``log``: the node's logger)."""

    def __init__(
        self,
        settings: NodeSettings,
        model_unit: str,
        monitor: CameraMonitor,
        extrinsics: dict[str, Extrinsics],
        log,
    ):
        self.settings = settings
        self.model_unit = model_unit
        self._monitor = monitor
        self._extrinsics = dict(extrinsics)
        self._infos: dict[str, CameraInfo] = {}
        self._info_keys: dict[str, tuple] = {}
        self._log = log
        self._camera_logs = {c: log.get_child(c) for c in settings.cameras}

    def on_camera_info(self, name: str, msg: CameraInfo) -> None:
        self._monitor.count_info(name)
        key = _info_key(msg)
        if self._info_keys.get(name) == key:
            return  # the usual case: the same calibration at the camera's frame rate
        self._info_keys[name] = key
        self._infos[name] = msg
        self._update(name)

    def on_rig(self, msg: CameraRig) -> None:
        settings = self.settings
        frame = msg.header.frame_id
        if frame and frame != settings.world_frame:
            self._log.error(
                f"rig on {settings.rig_topic} is in frame '{frame}', not world_frame "
                f"'{settings.world_frame}': ignored (no tf2 here to transform it)",
                throttle_duration_sec=THROTTLE_S,
            )
            return
        try:
            cameras = rig_to_cameras(msg, unit="m")
        except ValueError as exc:  # CameraError is a ValueError
            self._log.error(f"invalid rig on {settings.rig_topic}: {exc}", throttle_duration_sec=THROTTLE_S)
            return
        used = [n for n in settings.cameras if n in cameras]
        for name in used:
            cam = cameras[name]
            self._extrinsics[name] = Extrinsics(np.array(cam.R), np.array(cam.t), cam.unit, "rig_topic")
            self._update(name)
        lacking = [n for n in settings.cameras if n not in cameras]
        self._log.info(
            f"rig received on {settings.rig_topic}: extrinsics for {used}"
            + (f"; not in the rig: {lacking}" if lacking else "")
        )

    def warn_lacking_extrinsics(self, seconds_since_start: float) -> None:
        """After a grace period, warn (throttled) of cameras with camera_info but no extrinsics."""
        if seconds_since_start <= RIG_GRACE_S:
            return
        lacking = [n for n in self.settings.cameras if n in self._infos and n not in self._extrinsics]
        if lacking:
            self._log.warning(
                f"cameras {lacking} excluded: no extrinsics for them (not in rig_file, "
                f"nothing on {self.settings.rig_topic or 'rig_topic (disabled)'} "
                f"after {RIG_GRACE_S:g} s)",
                throttle_duration_sec=THROTTLE_S,
            )

    def _update(self, name: str) -> None:
        from lt_core.camera import CameraError

        info, extrinsics = self._infos.get(name), self._extrinsics.get(name)
        camera, problem = None, ""
        if info is None:
            problem = "no camera_info received yet"
        elif extrinsics is None:
            problem = "no extrinsics (not in rig_file, nothing on rig_topic yet)"
        else:
            try:
                camera = camera_from_camera_info(
                    info,
                    name=name,
                    R=extrinsics.R,
                    t=extrinsics.t,
                    unit=extrinsics.unit,
                    use_rectified=self.settings.rectified,
                ).with_unit(self.model_unit)
            except (CameraError, ValueError) as exc:
                problem = f"invalid camera_info: {exc}"
        was_ok = self._monitor.calibration(name) is not None
        self._monitor.set_calibration(name, camera, problem)
        self._log_change(name, camera, problem, info is not None, extrinsics, was_ok)

    def _log_change(self, name, camera, problem: str, has_info: bool, extrinsics, was_ok: bool) -> None:
        log = self._camera_logs[name]
        rig_topic = self.settings.rig_topic
        if camera is None and has_info and extrinsics is None and rig_topic:
            # At start-up camera_info usually comes before the latched rig: not yet a problem
            # (the camera's diagnostics say what it lacks; warn_lacking_extrinsics warns if it lasts).
            log.info(f"camera {name}: waiting for its extrinsics on {rig_topic}", once=True)
        elif camera is None and has_info:
            log.warning(
                f"camera {name}: bad calibration, camera excluded: {problem}",
                throttle_duration_sec=THROTTLE_S,
            )
        elif camera is not None and not was_ok:
            log.info(
                f"camera {name}: calibration ok ({camera.width}x{camera.height}, fx {camera.fx:.1f}, "
                f"extrinsics from {extrinsics.source})"
            )
