"""The writer's ROS parameters: names, defaults, and the checks on their values.

Plain Python apart from :meth:`WriterConfig.from_node`, so that ``shmtf-writer
--help`` and the tests can use the table without ROS. A parameter given on the command line
(or in a parameter file) that is none of these is refused, naming the nearest real one
(:func:`unknown_parameters`): a misspelled ``-p segmnt:=...`` would otherwise be ignored and
the writer create the default segment.

=================  ======  =========  ==================================================
name               type    default    meaning
=================  ======  =========  ==================================================
segment            string  ""         shm name; "" = ``$SHMTF_SEGMENT`` or
                                      ``/shmtf_domain_<ROS_DOMAIN_ID>``
max_frames         int     512        frame capacity, parents included (1..2^20)
ring_capacity      int     1024       samples kept per dynamic frame (2..2^20)
name_capacity      int     128        longest frame id in bytes (multiple of 8, 8..4096)
cache_time         double  10.0       seconds of history per dynamic frame (tf2's)
raw                bool    true       C CDR fast path; false = generated messages
heartbeat_hz       double  20.0       header clock/heartbeat rate, 10..1000
diagnostics_hz     double  1.0        /diagnostics rate, 0 (off) or 0.1..10
use_sim_time       bool    false      follow ``/clock`` (rclpy's own parameter)
=================  ======  =========  ==================================================
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

from shmtf.errors import WriterConfigError
from shmtf.ingest.store import DEFAULT_HEARTBEAT_HZ
from shmtf.naming import normalize_segment_name
from shmtf.segment import Capacities

__all__ = [
    "DEFAULT_DIAGNOSTICS_HZ",
    "DEFAULT_HEARTBEAT_HZ",
    "PARAMETERS",
    "WriterConfig",
    "parameters_help",
    "unknown_parameters",
]

#: Rate of the DiagnosticArray on /diagnostics (diagnostic_updater's default period is 1 s).
DEFAULT_DIAGNOSTICS_HZ = 1.0
#: The range of a non-zero ``diagnostics_hz``.
_DIAGNOSTICS_RANGE = (0.1, 10.0)

#: name -> (default, description), in the order --help lists them.
PARAMETERS: dict[str, tuple[Any, str]] = {
    "segment": (
        "",
        "shared-memory segment name; empty: $SHMTF_SEGMENT or /shmtf_domain_<ROS_DOMAIN_ID>",
    ),
    "max_frames": (
        Capacities.max_frames,
        "frames the segment can hold, parents included (1..1048576)",
    ),
    "ring_capacity": (Capacities.ring_capacity, "samples kept per dynamic frame (2..1048576)"),
    "name_capacity": (
        Capacities.name_capacity,
        "longest frame id in bytes (a multiple of 8, 8..4096)",
    ),
    "cache_time": (
        Capacities.cache_time_ns / 1e9,
        "seconds of history a dynamic frame keeps (tf2's cache time)",
    ),
    "raw": (True, "parse serialized TFMessage CDR in C (true) or take generated messages (false)"),
    "heartbeat_hz": (DEFAULT_HEARTBEAT_HZ, "rate of the header's clock and heartbeat (10..1000)"),
    "diagnostics_hz": (
        DEFAULT_DIAGNOSTICS_HZ,
        "rate of the writer's DiagnosticArray on /diagnostics (0: off, else 0.1..10)",
    ),
}
#: Parameters rclpy declares on every node, which the writer accepts too.
_RCLPY_PARAMETERS = ("use_sim_time", "start_type_description_service")
#: Declared with dynamic typing, so that `-p cache_time:=5` (an integer) is accepted.
_NUMBERS = ("cache_time", "heartbeat_hz", "diagnostics_hz")
_RANGES = {"max_frames": (1, 1 << 20), "ring_capacity": (2, 1 << 20), "name_capacity": (8, 4096)}


def parameters_help() -> str:
    """The parameter table for ``--help``."""
    lines = ["parameters (--ros-args -p NAME:=VALUE):"]
    for name, (default, description) in PARAMETERS.items():
        shown = {True: "true", False: "false"}.get(
            default, repr(default) if default == "" else default
        )
        lines.append(f"  {name:<14} {description} [default {shown}]")
    lines.append(
        "  use_sim_time   follow /clock and write sim time into the header [default false]"
    )
    return "\n".join(lines)


def unknown_parameters(given: Iterable[str]) -> str | None:
    """Why parameters ``given`` to the writer are refused (some are not its own), or None.

    Each unknown name is named with the nearest real parameter, when one is near enough
    (``max_frame`` -> ``max_frames``), else the list of real ones.
    """
    known = [*PARAMETERS, *_RCLPY_PARAMETERS]
    unknown = sorted(set(given) - set(known))
    if not unknown:
        return None
    parts = []
    for name in unknown:
        near = difflib.get_close_matches(name, known, n=1, cutoff=0.6)
        parts.append(f"{name!r} (did you mean {near[0]!r}?)" if near else repr(name))
    plural = "s" if len(unknown) > 1 else ""
    return (
        f"unknown parameter{plural} {', '.join(parts)}; the writer's parameters are "
        f"{', '.join(known)} (see --help)"
    )


@dataclass(frozen=True)
class WriterConfig:
    """The writer's parameters, checked."""

    segment: str
    capacities: Capacities
    raw: bool
    heartbeat_hz: float
    use_sim_time: bool
    #: Rate of /diagnostics; 0 publishes none.
    diagnostics_hz: float = DEFAULT_DIAGNOSTICS_HZ

    @classmethod
    def from_values(cls, values: Mapping[str, Any], use_sim_time: bool = False) -> WriterConfig:
        """Check raw parameter values (missing ones take their defaults).

        Raises:
            WriterConfigError: a wrong type or an out-of-range value, naming the parameter.
        """
        v = {name: values.get(name, default) for name, (default, _) in PARAMETERS.items()}
        for name in _NUMBERS:
            if isinstance(v[name], bool) or not isinstance(v[name], (int, float)):
                raise WriterConfigError(f"parameter {name} must be a number, not {v[name]!r}")
        for name, (low, high) in _RANGES.items():
            if (
                isinstance(v[name], bool)
                or not isinstance(v[name], int)
                or not low <= v[name] <= high
            ):
                raise WriterConfigError(
                    f"parameter {name} must be an integer within {low}..{high}, not {v[name]!r}"
                )
        if v["name_capacity"] % 8:
            raise WriterConfigError(
                f"parameter name_capacity must be a multiple of 8, not {v['name_capacity']}"
            )
        cache_ns = round(float(v["cache_time"]) * 1e9)
        if cache_ns <= 0:
            raise WriterConfigError(f"parameter cache_time must be positive, not {v['cache_time']}")
        hz = float(v["heartbeat_hz"])
        if not 10.0 <= hz <= 1000.0:
            raise WriterConfigError(
                f"parameter heartbeat_hz must be within 10..1000 (readers call a writer stale "
                f"after "
                f"1 s without a heartbeat), not {hz:g}"
            )
        diagnostics_hz = float(v["diagnostics_hz"])
        slowest, fastest = _DIAGNOSTICS_RANGE
        if diagnostics_hz != 0.0 and not slowest <= diagnostics_hz <= fastest:
            raise WriterConfigError(
                f"parameter diagnostics_hz must be 0 (off) or within {slowest:g}..{fastest:g}, "
                f"not {diagnostics_hz:g}"
            )
        if not isinstance(v["raw"], bool):
            raise WriterConfigError(f"parameter raw must be true or false, not {v['raw']!r}")
        try:
            segment = normalize_segment_name(str(v["segment"]).strip() or None)
        except ValueError as exc:
            raise WriterConfigError(f"parameter segment: {exc}") from None
        caps = Capacities(v["max_frames"], v["ring_capacity"], v["name_capacity"], cache_ns)
        return cls(segment, caps, v["raw"], hz, bool(use_sim_time), diagnostics_hz)

    @classmethod
    def from_node(cls, node: Any) -> WriterConfig:
        """Declare the parameters (read-only) on an rclpy node and check their values.

        Raises:
            WriterConfigError: as :meth:`from_values`, a value rclpy itself refused, or a
                parameter given that is not the writer's (:func:`unknown_parameters`).
        """
        from rcl_interfaces.msg import ParameterDescriptor
        from rclpy.exceptions import ParameterException

        # What -p and --params-file gave this node. rclpy 7.1 keeps it in this attribute (no
        # public accessor); an rclpy without it skips the check rather than refuse to start.
        problem = unknown_parameters(getattr(node, "_parameter_overrides", {}))
        if problem is not None:
            raise WriterConfigError(problem)

        values: dict[str, Any] = {}
        for name, (default, description) in PARAMETERS.items():
            descriptor = ParameterDescriptor(
                description=description, read_only=True, dynamic_typing=name in _NUMBERS
            )
            try:
                values[name] = node.declare_parameter(name, default, descriptor).value
            except ParameterException as exc:
                raise WriterConfigError(f"parameter {name}: {exc}") from None
        return cls.from_values(values, bool(node.get_parameter("use_sim_time").value))
