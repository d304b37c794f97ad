"""The conversion registries behind ``Buffer.transform()``, with tf2_ros's interface.

tf2_ros keeps two class-level registries: ``TransformRegistration`` (message type ->
``do_transform(obj, TransformStamped)``) and ``ConvertRegistration`` (to/from message and
direct conversions, used for ``new_type=``). Conversion modules (tf2_geometry_msgs,
tf2_sensor_msgs, user code) add to them at import, and ``transform()`` looks the object's
type up there.

The classes here have the same methods and behave the same way. Where tf2_ros is
importable, they *are* views of tf2_ros's registries: ``add`` writes into tf2_ros's map
and ``get`` reads it, so a type registered by the real tf2_geometry_msgs or by user code
through ``tf2_ros.TransformRegistration()`` is found by ``shmtf.Buffer.transform()``, and
what ``shmtf.tf2_geometry_msgs`` registers is found by tf2_ros. Without tf2_ros, a map of
their own is kept. tf2_ros (which imports rclpy) is looked for on first use, never at
``import shmtf``.

An unregistered type raises :class:`shmtf.errors.TypeException`, tf2_ros's message,
which is also a ``TransformException``.
"""

from __future__ import annotations

import copy
import threading
from collections.abc import Callable
from typing import Any

from shmtf.errors import TypeException

__all__ = [
    "ConvertRegistration",
    "TransformRegistration",
    "convert",
    "fast_path",
    "lookup_conversion",
    "register_fast_path",
    "tf2_ros_registries",
]

TransformCallback = Callable[[Any, Any], Any]
_UNSET: Any = object()
_lock = threading.Lock()
_tf2_ros: Any = _UNSET  # tf2_ros.buffer_interface, None when not importable, unset until asked
_their_map: dict[Any, Any] | None = None  # tf2_ros's TransformRegistration map, read directly


def tf2_ros_registries() -> Any:
    """tf2_ros's ``buffer_interface`` module when the real tf2_ros imports, else None.

    A stand-in tf2_ros that is shmtf itself (its registries are these classes) counts as
    none, so that the two never delegate to each other.
    """
    global _tf2_ros, _their_map  # noqa: PLW0603 - looked up once, on first use
    if _tf2_ros is _UNSET:
        with _lock:
            if _tf2_ros is _UNSET:
                bi = _find_tf2_ros()
                if bi is not None:
                    # the class-level dict behind tf2_ros's add/get (name-mangled): reading it
                    # directly saves transform() a Python call; without it, its get() is used
                    found = getattr(
                        bi.TransformRegistration, "_TransformRegistration__type_map", None
                    )
                    _their_map = found if isinstance(found, dict) else None
                _tf2_ros = bi
    return _tf2_ros


def _find_tf2_ros() -> Any:
    try:
        import tf2_ros.buffer_interface as bi
    except Exception:  # not installed, or installed without its dependencies
        return None
    treg = getattr(bi, "TransformRegistration", None)
    creg = getattr(bi, "ConvertRegistration", None)
    if treg is None or creg is None or treg is TransformRegistration:
        return None
    if getattr(treg, "__module__", "").startswith("shmtf"):
        return None
    return bi


#: do_transform function -> the same conversion taking a shmtf.Transform (see register_fast_path).
_fast_paths: dict[Any, Callable[[Any, Any], Any]] = {}


def register_fast_path(do_transform: Any, with_core_transform: Callable[[Any, Any], Any]) -> None:
    """Declare that ``with_core_transform(obj, shmtf.Transform)`` equals ``do_transform``.

    ``Buffer.transform()`` then skips building the ``TransformStamped``: when the callback
    registered for an object's type *is* ``do_transform`` it looks up a ``shmtf.Transform``
    and calls ``with_core_transform``. A type re-registered with another function (by
    tf2_geometry_msgs, or user code) goes the ordinary way.
    """
    _fast_paths[do_transform] = with_core_transform


def fast_path(do_transform: Any) -> Callable[[Any, Any], Any] | None:
    """The fast variant declared for ``do_transform``, if any."""
    return _fast_paths.get(do_transform)


def lookup_conversion(key: Any) -> tuple[TransformCallback, Callable[[Any, Any], Any] | None]:
    """``(TransformRegistration().get(key), its fast variant or None)`` in one call.

    ``Buffer.transform()`` calls this once per object; it is the same lookup as ``get``.
    """
    if _tf2_ros is None:  # no tf2_ros: our own map
        found = TransformRegistration._type_map.get(key)
    elif _their_map is not None:  # tf2_ros's map, read directly
        found = _their_map.get(key)
    else:  # not looked for yet, or a tf2_ros whose map is not where expected
        cb = TransformRegistration().get(key)
        return cb, _fast_paths.get(cb)
    if found is None:
        raise _not_loaded(key)
    return found, _fast_paths.get(found)


def _their_type_error() -> type[BaseException] | tuple[()]:
    bi = tf2_ros_registries()
    return getattr(bi, "TypeException", ()) if bi is not None else ()


def _not_loaded(key: Any) -> TypeException:
    return TypeException(f"Type {key!s} is not loaded or supported")


class TransformRegistration:
    """tf2_ros's ``TransformRegistration``: message type -> ``do_transform(obj, transform)``.

    The map is class-level (every instance sees every registration), as in tf2_ros; where
    tf2_ros is importable it is tf2_ros's own map.
    """

    _type_map: dict[Any, TransformCallback] = {}  # noqa: RUF012 - class-level by design

    def add(self, key: Any, callback: TransformCallback) -> None:
        """Register ``callback(obj, TransformStamped) -> obj`` for objects of type ``key``."""
        bi = tf2_ros_registries()
        if bi is not None:
            bi.TransformRegistration().add(key, callback)
        TransformRegistration._type_map[key] = callback

    def get(self, key: Any) -> TransformCallback:
        """The callback registered for type ``key``.

        Raises:
            TypeException: nothing is registered for ``key`` (tf2_ros's message).
        """
        bi = tf2_ros_registries()
        if bi is not None:
            if _their_map is not None:
                found = _their_map.get(key)
                if found is None:
                    raise _not_loaded(key)
                return found  # type: ignore[no-any-return]
            try:
                return bi.TransformRegistration().get(key)  # type: ignore[no-any-return]
            except _their_type_error() as exc:
                raise _not_loaded(key) from exc
        try:
            return TransformRegistration._type_map[key]
        except KeyError:
            raise _not_loaded(key) from None

    def print_me(self) -> None:
        """Print the map (tf2_ros has this debugging aid too)."""
        bi = tf2_ros_registries()
        if bi is not None:
            bi.TransformRegistration().print_me()
        else:
            print(TransformRegistration._type_map)


class ConvertRegistration:
    """tf2_ros's ``ConvertRegistration``: to/from message and direct conversions for ``new_type``.

    Class-level maps, tf2_ros's own where tf2_ros is importable.
    """

    _to_msg: dict[Any, Callable[[Any], Any]] = {}  # noqa: RUF012 - class-level by design
    _from_msg: dict[Any, Callable[[Any], Any]] = {}  # noqa: RUF012
    _convert: dict[Any, Callable[[Any], Any]] = {}  # noqa: RUF012

    def add_from_msg(self, key: Any, callback: Callable[[Any], Any]) -> None:
        """Register how to build a ``key`` object from its message."""
        self._add("add_from_msg", ConvertRegistration._from_msg, key, callback)

    def add_to_msg(self, key: Any, callback: Callable[[Any], Any]) -> None:
        """Register how to turn a ``key`` object into a message."""
        self._add("add_to_msg", ConvertRegistration._to_msg, key, callback)

    def add_convert(self, key: tuple[Any, Any], callback: Callable[[Any], Any]) -> None:
        """Register a direct conversion for the type pair ``key`` = ``(from_type, to_type)``."""
        self._add("add_convert", ConvertRegistration._convert, key, callback)

    def get_from_msg(self, key: Any) -> Callable[[Any], Any]:
        """The from-message conversion of ``key``; TypeException if none."""
        return self._get("get_from_msg", ConvertRegistration._from_msg, key)

    def get_to_msg(self, key: Any) -> Callable[[Any], Any]:
        """The to-message conversion of ``key``; TypeException if none."""
        return self._get("get_to_msg", ConvertRegistration._to_msg, key)

    def get_convert(self, key: tuple[Any, Any]) -> Callable[[Any], Any]:
        """The direct conversion for ``(from_type, to_type)``; TypeException if none."""
        return self._get("get_convert", ConvertRegistration._convert, key)

    @staticmethod
    def _add(
        method: str, own: dict[Any, Callable[[Any], Any]], key: Any, cb: Callable[[Any], Any]
    ) -> None:
        bi = tf2_ros_registries()
        if bi is not None:
            getattr(bi.ConvertRegistration(), method)(key, cb)
        own[key] = cb

    @staticmethod
    def _get(method: str, own: dict[Any, Callable[[Any], Any]], key: Any) -> Callable[[Any], Any]:
        bi = tf2_ros_registries()
        if bi is not None:
            try:
                return getattr(bi.ConvertRegistration(), method)(key)  # type: ignore[no-any-return]
            except _their_type_error() as exc:
                raise _not_loaded(key) from exc
        try:
            return own[key]
        except KeyError:
            raise _not_loaded(key) from None


def convert(a: Any, b_type: Any) -> Any:
    """tf2_ros ``convert``: ``a`` as an object of type ``b_type``.

    A direct conversion registered for the pair wins; else an object already of that type
    is deep-copied; else ``a`` goes to its message and from there to ``b_type``.

    Raises:
        TypeException: no way from ``type(a)`` to ``b_type`` is registered.
    """
    reg = ConvertRegistration()
    try:
        direct = reg.get_convert((type(a), b_type))
    except TypeException:
        if type(a) is b_type:
            return copy.deepcopy(a)
        return reg.get_from_msg(b_type)(reg.get_to_msg(type(a))(a))
    return direct(a)
