"""Command-line tools shipped with shmtf: the demo, the simulated robot, the segment dump."""

__all__: list[str] = []
