"""Type stubs for shmtf._msgkernels (shmtf/core/msgkernels.c)."""

from typing import Any

from typing_extensions import Buffer as _Buf

def transform_xyz(
    data: _Buf,
    height: int,
    width: int,
    row_step: int,
    point_step: int,
    offsets: tuple[int, int, int],
    sizes: tuple[int, int, int],
    swap: bool,
    m: tuple[float, float, float, float, float, float, float, float, float, float, float, float],
    /,
) -> None: ...
def set_point_classes(point_stamped: type, header: type, time: type, point: type, /) -> None: ...
def blank(cls: type, /) -> Any: ...
def check_fields(cls: type, /) -> Any: ...
def point_stamped(transform: Any, x: float, y: float, z: float, /) -> Any: ...
