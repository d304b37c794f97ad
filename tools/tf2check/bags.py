"""Writing bags of transforms with rosbags' own writers, for tests and the bag differential.

A bag is written from *records*: ``(topic, bag_time_ns, transforms)``, each transform a tuple
``(parent, child, stamp_ns, (tx, ty, tz), (qx, qy, qz, qw))``, one TFMessage per record. The
storages: ``"mcap"`` and ``"sqlite3"`` (rosbag2, version 9) and ``"ros1"`` (a ROS 1 ``.bag``,
whose TFMessage carries ROS 1 headers with ``seq``). Nothing here needs ROS.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

__all__ = ["STORAGES", "Record", "TransformTuple", "bag_path", "serialize", "write_bag"]

TransformTuple = tuple[str, str, int, Sequence[float], Sequence[float]]
#: ``(topic, bag_time_ns, transforms)``; ``transforms`` as bytes is written as it is (a damaged
#: message, for tests).
Record = tuple[str, int, "Sequence[TransformTuple] | bytes"]

STORAGES = ("mcap", "sqlite3", "ros1")
_TF = "tf2_msgs/msg/TFMessage"
_S = 1_000_000_000
_ROS1_TFMESSAGE = "geometry_msgs/TransformStamped[] transforms"


def bag_path(directory: Path, stem: str, storage: str) -> Path:
    """Where a bag of ``storage`` goes: a rosbag2 directory, or a ``.bag`` file for ROS 1."""
    return directory / (f"{stem}.bag" if storage == "ros1" else stem)


def _typestore(storage: str) -> Any:
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    if storage != "ros1":
        return get_typestore(Stores.ROS2_JAZZY)
    store = get_typestore(Stores.ROS1_NOETIC)
    store.register(get_types_from_msg(_ROS1_TFMESSAGE, _TF))
    return store


def serialize(typestore: Any, transforms: Iterable[TransformTuple], ros1: bool) -> bytes:
    """One TFMessage of ``transforms``, serialized (CDR, or ROS 1 with ``ros1``)."""
    ty = typestore.types
    header_fields = dict(typestore.fielddefs["std_msgs/msg/Header"][1])
    items = []
    for parent, child, stamp, xyz, q in transforms:
        sec, nsec = divmod(int(stamp), _S)
        extra = {"seq": 0} if "seq" in header_fields else {}
        header = ty["std_msgs/msg/Header"](
            **extra, stamp=ty["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec), frame_id=parent
        )
        tr = ty["geometry_msgs/msg/Transform"](
            translation=ty["geometry_msgs/msg/Vector3"](x=xyz[0], y=xyz[1], z=xyz[2]),
            rotation=ty["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3]),
        )
        items.append(
            ty["geometry_msgs/msg/TransformStamped"](
                header=header, child_frame_id=child, transform=tr
            )
        )
    msg = ty[_TF](transforms=items)
    raw = typestore.serialize_ros1(msg, _TF) if ros1 else typestore.serialize_cdr(msg, _TF)
    return bytes(raw)


def write_bag(
    path: Path, records: Iterable[Record], storage: str = "mcap", *, extra_topics: bool = False
) -> Path:
    """Write ``records`` to a new bag at ``path`` with rosbags' writer for ``storage``.

    ``extra_topics`` adds an unrelated ``/chatter`` connection (a bag never holds only tf).
    Returns ``path``.
    """
    if storage not in STORAGES:
        raise ValueError(f"storage must be one of {STORAGES}, not {storage!r}")
    store = _typestore(storage)
    ros1 = storage == "ros1"
    if ros1:
        from rosbags.rosbag1 import Writer as Writer1

        writer: Any = Writer1(path)
    else:
        from rosbags.rosbag2 import StoragePlugin
        from rosbags.rosbag2 import Writer as Writer2

        plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
        writer = Writer2(path, version=9, storage_plugin=plugin)
    with writer:
        conns: dict[str, Any] = {}
        chatter = None
        if extra_topics:
            chatter = writer.add_connection("/chatter", "std_msgs/msg/String", typestore=store)
        for topic, bag_time, transforms in records:
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, _TF, typestore=store)
            raw = (
                transforms if isinstance(transforms, bytes) else serialize(store, transforms, ros1)
            )
            writer.write(conns[topic], int(bag_time), raw)
        if chatter is not None:
            text = store.types["std_msgs/msg/String"](data="hello")
            raw = (
                store.serialize_ros1(text, "std_msgs/msg/String")
                if ros1
                else (store.serialize_cdr(text, "std_msgs/msg/String"))
            )
            writer.write(chatter, 1, bytes(raw))
    return path
