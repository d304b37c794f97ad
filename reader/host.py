"""What the Buffer's mixins (``buffer_core.py``, ``transform_objects.py``) need of their Buffer.

Declared once, here, as a Protocol: the mixins' methods take ``self: BufferHost``, and
:class:`shmtf.Buffer` satisfies it by having these members. Nothing here is public API.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any, Protocol, TypeVar

if TYPE_CHECKING:
    from shmtf.reader.connection import Connection

    from shmtf import _core

__all__ = ["BufferHost"]

T = TypeVar("T")


class BufferHost(Protocol):
    """The Buffer as its mixins see it: its connection, one call, and its lookups."""

    _conn: Connection

    def _call(self, fn: Callable[[_core.Reader], T]) -> T:
        """``fn(reader)`` on the reader lookups go to now, with tf2's messages."""

    def _new_data(self) -> None:
        """Transforms were set on the Buffer: resolve what waits for them."""

    def frames(self) -> list[str]: ...

    def lookup(
        self, target_frame: str, source_frame: str, time: Any = 0, timeout: Any = 0.0
    ) -> _core.Transform: ...

    def lookup_full(
        self,
        target_frame: str,
        target_time: Any,
        source_frame: str,
        source_time: Any,
        fixed_frame: str,
        timeout: Any = 0.0,
    ) -> _core.Transform: ...

    def lookup_transform(
        self, target_frame: str, source_frame: str, time: Any, timeout: Any = None
    ) -> Any: ...

    def lookup_transform_full(
        self,
        target_frame: str,
        target_time: Any,
        source_frame: str,
        source_time: Any,
        fixed_frame: str,
        timeout: Any = None,
    ) -> Any: ...

    def can_transform(
        self,
        target_frame: str,
        source_frame: str,
        time: Any,
        timeout: Any = None,
        return_debug_tuple: bool = False,
    ) -> bool | tuple[bool, str]: ...

    def can_transform_full(
        self,
        target_frame: str,
        target_time: Any,
        source_frame: str,
        source_time: Any,
        fixed_frame: str,
        timeout: Any = None,
        return_debug_tuple: bool = False,
    ) -> bool | tuple[bool, str]: ...
