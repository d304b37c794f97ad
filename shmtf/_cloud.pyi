"""Type stubs for shmtf._cloud (shmtf/core/cloud.c)."""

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
