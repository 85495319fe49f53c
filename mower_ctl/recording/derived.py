"""The derived topics of a frame, for people, in Foxglove's schemas: the scan's point cloud
(decimated), the GNSS fix, the fused pose and the frame transforms, the obstacles, the tree
rows and the planned path as a scene, and log lines. Pure: a frame in, protobuf messages out
(the recorder's writer thread calls these, never the loop)."""

from __future__ import annotations

import logging
import math

import numpy as np
from foxglove_schemas_protobuf.Color_pb2 import Color
from foxglove_schemas_protobuf.CylinderPrimitive_pb2 import CylinderPrimitive
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
from foxglove_schemas_protobuf.LocationFix_pb2 import LocationFix
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.PackedElementField_pb2 import PackedElementField
from foxglove_schemas_protobuf.Point3_pb2 import Point3
from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud
from foxglove_schemas_protobuf.Pose_pb2 import Pose
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
from foxglove_schemas_protobuf.Quaternion_pb2 import Quaternion
from foxglove_schemas_protobuf.SceneEntity_pb2 import SceneEntity
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from foxglove_schemas_protobuf.Vector3_pb2 import Vector3
from google.protobuf.timestamp_pb2 import Timestamp

from mower_base.messages import GnssFix
from mower_ctl.frame import Frame, ScanOutcome
from mower_ctl.geo import RowFrame
from mower_ctl.recording.schemas import BASE_FRAME, LIDAR_FRAME, WORLD_FRAME

_F32 = PackedElementField.FLOAT32
_POINT_FIELDS = [
    PackedElementField(name="x", offset=0, type=_F32),
    PackedElementField(name="y", offset=4, type=_F32),
    PackedElementField(name="z", offset=8, type=_F32),
    PackedElementField(name="intensity", offset=12, type=_F32),
]
_LOG_LEVEL = {
    logging.DEBUG: Log.DEBUG,
    logging.INFO: Log.INFO,
    logging.WARNING: Log.WARNING,
    logging.ERROR: Log.ERROR,
    logging.CRITICAL: Log.FATAL,
}


def stamp(ns: int) -> Timestamp:
    return Timestamp(seconds=ns // 1_000_000_000, nanos=ns % 1_000_000_000)


def _yaw_quat(yaw_rad: float) -> Quaternion:
    return Quaternion(x=0.0, y=0.0, z=math.sin(yaw_rad / 2), w=math.cos(yaw_rad / 2))


def point_cloud(frame: Frame, ns: int, decimate: int) -> PointCloud | None:
    """The tick's scan in the LiDAR frame, every ``decimate``-th point; only a scan
    perception looked at (its points are decoded already: none is decoded for this)."""
    seen, scan = frame.seen, frame.drained.scan
    if seen is None or scan is None or seen.outcome is not ScanOutcome.PERCEIVED:
        return None
    pts = scan.points[::decimate]
    packed = np.empty((len(pts), 4), np.float32)
    packed[:, 0], packed[:, 1], packed[:, 2] = pts["x"], pts["y"], pts["z"]
    names = pts.dtype.names or ()
    packed[:, 3] = pts["intensity"] if "intensity" in names else 0.0
    return PointCloud(
        timestamp=stamp(ns),
        frame_id=LIDAR_FRAME,
        pose=Pose(position=Vector3(), orientation=_yaw_quat(0.0)),
        point_stride=16,
        fields=_POINT_FIELDS,
        data=packed.tobytes(),
    )


def location_fixes(frame: Frame, ns_of) -> list[tuple[int, LocationFix]]:
    out = []
    for m in frame.drained.gnss:
        if not isinstance(m, GnssFix):
            continue
        ns = ns_of(m.stamp_s)
        cov = [0.0] * 9
        kind = LocationFix.UNKNOWN
        if math.isfinite(m.sigma_lat_m) and math.isfinite(m.sigma_lon_m):
            cov[0], cov[4] = m.sigma_lon_m**2, m.sigma_lat_m**2
            cov[8] = m.sigma_alt_m**2 if math.isfinite(m.sigma_alt_m) else 0.0
            kind = LocationFix.DIAGONAL_KNOWN
        out.append(
            (
                ns,
                LocationFix(
                    timestamp=stamp(ns),
                    frame_id="gnss",
                    latitude=m.lat_deg,
                    longitude=m.lon_deg,
                    altitude=m.alt_m,
                    position_covariance=cov,
                    position_covariance_type=kind,
                ),
            )
        )
    return out


def transforms(frame: Frame, ns: int, lidar_mount: tuple[float, float, float, float]):
    """world -> base_link (the fused pose) and base_link -> lidar (its mounting: x, y, z,
    yaw); and the pose itself."""
    if frame.localized is None:
        return None, None
    p = frame.localized.pose
    t = stamp(ns)
    base = FrameTransform(
        timestamp=t,
        parent_frame_id=WORLD_FRAME,
        child_frame_id=BASE_FRAME,
        translation=Vector3(x=p.x_m, y=p.y_m, z=0.0),
        rotation=_yaw_quat(p.yaw_rad),
    )
    x, y, z, yaw = lidar_mount
    lidar = FrameTransform(
        timestamp=t,
        parent_frame_id=BASE_FRAME,
        child_frame_id=LIDAR_FRAME,
        translation=Vector3(x=x, y=y, z=z),
        rotation=_yaw_quat(yaw),
    )
    pose = PoseInFrame(
        timestamp=t,
        frame_id=WORLD_FRAME,
        pose=Pose(position=Vector3(x=p.x_m, y=p.y_m, z=0.0), orientation=_yaw_quat(p.yaw_rad)),
    )
    return FrameTransforms(transforms=[base, lidar]), pose


def _color(r: float, g: float, b: float, a: float = 1.0) -> Color:
    return Color(r=r, g=g, b=b, a=a)


def scene(frame: Frame, ns: int, rows: RowFrame, row_width_m: float, row_length_m: float):
    """Obstacles (persons red), the two tree rows and the planned path, in the world frame."""
    t = stamp(ns)
    entities = []
    seen = frame.seen
    if seen is not None and len(seen.obstacles_sd):
        enu = rows.to_enu_array(np.asarray(seen.obstacles_sd, float))
        cyl = [
            CylinderPrimitive(
                pose=Pose(
                    position=Vector3(x=float(e[0]), y=float(e[1]), z=0.5),
                    orientation=_yaw_quat(0.0),
                ),
                size=Vector3(x=2 * float(r), y=2 * float(r), z=1.0),
                bottom_scale=1.0,
                top_scale=1.0,
                color=_color(1, 0.1, 0.1, 0.8) if person else _color(1, 0.6, 0.1, 0.8),
            )
            for e, r, person in zip(enu, seen.radii_m, seen.persons, strict=False)
        ]
        entities.append(
            SceneEntity(timestamp=t, frame_id=WORLD_FRAME, id="obstacles", cylinders=cyl)
        )
    half = row_width_m / 2
    lines = []
    for d in (-half, half):
        ends = rows.to_enu_array(np.array([[0.0, d], [row_length_m, d]]))
        lines.append(_line(ends, _color(0.2, 0.7, 0.2), 0.1))
    tracking = frame.tracking
    if tracking is not None and tracking.reference_sd is not None and len(tracking.reference_sd):
        lines.append(
            _line(
                rows.to_enu_array(np.asarray(tracking.reference_sd, float)),
                _color(0.2, 0.4, 1.0),
                0.05,
            )
        )
    entities.append(SceneEntity(timestamp=t, frame_id=WORLD_FRAME, id="rows_path", lines=lines))
    return SceneUpdate(entities=entities)


def _line(enu: np.ndarray, color: Color, thickness_m: float) -> LinePrimitive:
    return LinePrimitive(
        type=LinePrimitive.LINE_STRIP,
        pose=Pose(position=Vector3(), orientation=_yaw_quat(0.0)),
        thickness=thickness_m,
        scale_invariant=False,
        points=[Point3(x=float(x), y=float(y), z=0.0) for x, y in enu],
        color=color,
    )


def log_message(record: logging.LogRecord, ns: int) -> Log:
    return Log(
        timestamp=stamp(ns),
        level=_LOG_LEVEL.get(record.levelno, Log.UNKNOWN),
        message=record.getMessage(),
        name=record.name,
        file=record.pathname,
        line=record.lineno,
    )
