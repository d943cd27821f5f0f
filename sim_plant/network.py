"""Pipe networks: a centre line of straight and bend segments, read from TOML.

Geometry conventions
--------------------
The centre line starts at the origin heading ``start_direction`` (world frame, z up).
Along it runs a parallel-transported frame (t, n1, n2), n1 starting at ``start_normal``
and n2 = t x n1. Roll angles (the robot's orientation, a bend's ``plane_deg``, a patch's
``center_deg``) are measured in the (n1, n2) plane from n1 towards n2. A bend's
``plane_deg`` is the roll angle of its centre of curvature, so a track at roll angle
alpha sits at mu = alpha - plane_deg from the bend's inner side (Kim et al.'s mu).

File format (see ``networks/paper.toml``)::

    name = "paper"
    pipe_inner_radius_mm = 137.96
    start_direction = [0, 0, 1]
    start_normal = [1, 0, 0]
    [[segment]]                 # one table per segment, in order
    name = "vertical"
    kind = "straight"           # or "bend"
    length_mm = 550.0           # straight only
    angle_deg = 90.0            # bend only
    radius_mm = 418.79          # bend only, centre-line radius
    plane_deg = 0.0             # bend only, optional (default 0)
    [[patch]]                   # optional wall patches with their own friction
    segment = "horizontal"
    start_mm = 0.0              # from the segment's start, along the centre line
    length_mm = 350.0
    center_deg = 0.0            # roll angle of the patch centre
    width_deg = 60.0
    friction = 0.05
    [robot]                     # optional: robot parameters this scenario needs
    spring_preload_mm = 0.67    # (names from sim_plant/params.py; --param still wins)
"""

from __future__ import annotations

import bisect
import dataclasses
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from inpipe.errors import NetworkFileError
from sim_plant.params import MAX_FRICTION, PARAM_RANGES, RobotParams

NETWORKS_DIR = Path(__file__).with_name("networks")
Vector = NDArray[np.float64]

# -- bounds of a network file (the reasons: docs/input-bounds.md) ------------------------
#: Longest network [mm]: the reach of a tethered pipe crawler (cable reels of 1-2 km);
#: the built-in 1 km pipeline fits.
MAX_LENGTH_MM = 2_000_000.0
#: Shortest segment [mm]: no pipe fitting is shorter; the estimator's position is good
#: to about a millimetre, so a shorter segment is below anything the run can tell.
MIN_SEGMENT_MM = 1.0
#: Most segments: a 2 km network of fittings 1 m long on average.
MAX_SEGMENTS = 2_000
#: Most wall patches (each is looked at for every track in every substep).
MAX_PATCHES = 200
#: Largest file: ten times what MAX_SEGMENTS segments and MAX_PATCHES patches take.
MAX_FILE_BYTES = 1_000_000
#: Largest pipe inner radius [mm]: a 2 m bore is a tunnel, no pipe for a robot whose
#: modules reach the wall on springs of a few centimetres' travel.
MAX_PIPE_RADIUS_MM = 1_000.0
#: Largest bend radius [mm]: a pipeline's field bend of 40 pipe diameters in the largest
#: pipe; a larger radius is a straight to within the encoders' resolution.
MAX_BEND_RADIUS_MM = 80_000.0


@dataclass(frozen=True)
class Segment:
    """One piece of centre line; curvature is a 2-vector in the transported (n1, n2) frame."""

    name: str
    kind: str  # "straight" | "bend"
    s_start_mm: float
    length_mm: float
    radius_mm: float | None = None
    angle_deg: float | None = None
    plane_deg: float = 0.0

    @property
    def s_end_mm(self) -> float:
        return self.s_start_mm + self.length_mm

    @property
    def curvature_per_mm(self) -> tuple[float, float]:
        if self.radius_mm is None:
            return (0.0, 0.0)
        k = 1.0 / self.radius_mm
        phi = math.radians(self.plane_deg)
        return (k * math.cos(phi), k * math.sin(phi))


@dataclass(frozen=True)
class WallPatch:
    """A region of the pipe wall with its own friction coefficient."""

    segment: str
    s_start_mm: float  # absolute arc length
    s_end_mm: float
    center_deg: float
    width_deg: float
    friction: float

    def covers_angle(self, roll_deg: float) -> bool:
        delta = (roll_deg - self.center_deg + 180.0) % 360.0 - 180.0
        return abs(delta) <= self.width_deg / 2.0


@dataclass(frozen=True)
class Frame:
    """Position-independent orientation of the transported frame at one arc length."""

    t: Vector
    n1: Vector
    n2: Vector


Vec3 = tuple[float, float, float]
#: A frame as plain floats: (t, n1, n2), each a world-frame unit vector.
FrameTuple = tuple[Vec3, Vec3, Vec3]


def _vec3(v: Vector) -> Vec3:
    return (float(v[0]), float(v[1]), float(v[2]))


def _cross(a: Vec3, b: Vec3) -> Vec3:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def cross3(a: Vector, b: Vector) -> Vector:
    """Cross product of two 3-vectors (numpy's general ``cross`` is slow at this size)."""
    return np.array((a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                     a[0] * b[1] - a[1] * b[0]))


def _rotate(v: Vec3, axis: Vec3, c: float, s: float) -> Vec3:
    """Rodrigues' rotation of ``v`` about the unit ``axis`` by the angle whose cosine and
    sine are ``c`` and ``s`` (scalar arithmetic: numpy's overhead dominates at this size)."""
    ax, ay, az = axis
    vx, vy, vz = v
    k = (ax * vx + ay * vy + az * vz) * (1.0 - c)
    return (vx * c + (ay * vz - az * vy) * s + ax * k,
            vy * c + (az * vx - ax * vz) * s + ay * k,
            vz * c + (ax * vy - ay * vx) * s + az * k)


class Network:
    """A pipe network: segments in order, wall patches, inner radius."""

    def __init__(
        self,
        name: str,
        pipe_inner_radius_mm: float,
        segments: list[Segment],
        patches: list[WallPatch],
        start_direction: Vector,
        start_normal: Vector,
        source: Path | None = None,
        robot_overrides: dict[str, float] | None = None,
    ) -> None:
        self.name = name
        #: Robot parameters the scenario sets (the file's optional [robot] table).
        self.robot_overrides = dict(robot_overrides or {})
        self.pipe_inner_radius_mm = pipe_inner_radius_mm
        self.segments = segments
        self.patches = patches
        self.source = source
        self._ends = [seg.s_end_mm for seg in segments]
        t0 = _vec3(start_direction)
        n0 = _vec3(start_normal)
        frame: FrameTuple = (t0, n0, _cross(t0, n0))
        #: per segment: the frame at its start and, for a bend, its rotation axis
        self._starts: list[tuple[FrameTuple, Vec3 | None]] = []
        for seg in segments:
            axis = self._axis(frame, seg)
            self._starts.append((frame, axis))
            frame = self._advance(frame, seg, axis, seg.length_mm)

    @property
    def length_mm(self) -> float:
        return self.segments[-1].s_end_mm

    def segment_index(self, s_mm: float) -> int:
        index = bisect.bisect_right(self._ends, s_mm)
        return min(index, len(self.segments) - 1)

    @staticmethod
    def _axis(frame: FrameTuple, seg: Segment) -> Vec3 | None:
        """The bend's rotation axis, t x (unit vector towards the centre of curvature)."""
        if seg.radius_mm is None:
            return None
        phi = math.radians(seg.plane_deg)
        c, s = math.cos(phi), math.sin(phi)
        _, n1, n2 = frame
        towards = (c * n1[0] + s * n2[0], c * n1[1] + s * n2[1], c * n1[2] + s * n2[2])
        return _cross(frame[0], towards)

    @staticmethod
    def _advance(frame: FrameTuple, seg: Segment, axis: Vec3 | None,
                 ds_mm: float) -> FrameTuple:
        if axis is None or seg.radius_mm is None or ds_mm == 0.0:
            return frame
        angle = ds_mm / seg.radius_mm
        c, s = math.cos(angle), math.sin(angle)
        return (_rotate(frame[0], axis, c, s), _rotate(frame[1], axis, c, s),
                _rotate(frame[2], axis, c, s))

    def frame_tuple(self, s_mm: float) -> FrameTuple:
        """:meth:`frame` as plain floats ``(t, n1, n2)`` (the simulator's hot path)."""
        index = self.segment_index(s_mm)
        seg = self.segments[index]
        ds = min(max(s_mm - seg.s_start_mm, 0.0), seg.length_mm)
        start, axis = self._starts[index]
        return self._advance(start, seg, axis, ds)

    def frame(self, s_mm: float) -> Frame:
        """The transported frame (world coordinates) at arc length ``s_mm``."""
        t, n1, n2 = self.frame_tuple(s_mm)
        return Frame(np.array(t), np.array(n1), np.array(n2))

    def mean_curvature(self, s_mm: float, window_mm: float) -> tuple[float, float]:
        """Curvature 2-vector (1/mm, in the n1/n2 frame) averaged over a window centred
        at ``s_mm``; beyond the network's ends the pipe counts as straight."""
        lo, hi = s_mm - window_mm / 2.0, s_mm + window_mm / 2.0
        k1 = k2 = 0.0
        first = bisect.bisect_right(self._ends, lo)  # the segments the window overlaps
        last = bisect.bisect_left(self._ends, hi)
        for seg in self.segments[first:last + 1]:
            if seg.radius_mm is None or seg.s_end_mm <= lo or seg.s_start_mm >= hi:
                continue
            overlap = min(hi, seg.s_end_mm) - max(lo, seg.s_start_mm)
            c1, c2 = seg.curvature_per_mm
            k1 += c1 * overlap
            k2 += c2 * overlap
        return (k1 / window_mm, k2 / window_mm)

    def contact_friction(
        self, s_mm: float, roll_deg: float, window_mm: float, base: float
    ) -> float:
        """Friction under a track at roll angle ``roll_deg`` whose contact spans a window
        centred at ``s_mm``: wall patches count by the fraction of the window they cover."""
        if not self.patches:
            return base
        lo, hi = s_mm - window_mm / 2.0, s_mm + window_mm / 2.0
        mu = base
        for patch in self.patches:
            overlap = min(hi, patch.s_end_mm) - max(lo, patch.s_start_mm)
            if overlap > 0.0 and patch.covers_angle(roll_deg):
                mu += (patch.friction - base) * overlap / window_mm
        return mu


# -- loading -----------------------------------------------------------------------------
class _Reader:
    """Typed field access that names file, segment and field in every error."""

    def __init__(self, path: Path, where: str, table: dict[str, Any]) -> None:
        self.path, self.where, self.table = path, where, table

    def fail(self, field: str, problem: str) -> NetworkFileError:
        return NetworkFileError(f"{self.path}: {self.where}: field {field!r}: {problem}")

    def number(self, field: str, *, default: float | None = None, positive: bool = False,
               minimum: float | None = None, maximum: float | None = None) -> float:
        if field not in self.table:
            if default is not None:
                return default
            raise self.fail(field, "missing")
        value = self.table[field]
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.fail(field, f"expected a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise self.fail(field, "must be finite")
        if positive and value <= 0.0:
            raise self.fail(field, f"must be positive, got {value:g}")
        if minimum is not None and value < minimum:
            raise self.fail(field, f"must be at least {minimum:.10g}, got {value:g}")
        if maximum is not None and value > maximum:
            raise self.fail(field, f"must be at most {maximum:.10g}, got {value:g}")
        return value

    def text(self, field: str, default: str | None = None) -> str:
        value = self.table.get(field, default)
        if not isinstance(value, str) or not value:
            raise self.fail(field, "expected a non-empty string" if field in self.table
                            else "missing")
        return value

    def unit_vector(self, field: str, default: tuple[float, float, float]) -> Vector:
        value = self.table.get(field, list(default))
        if (not isinstance(value, list) or len(value) != 3
                or not all(isinstance(x, int | float) and not isinstance(x, bool)
                           for x in value)):
            raise self.fail(field, "expected a list of three numbers")
        vec = np.array(value, dtype=float)
        norm = float(np.linalg.norm(vec))
        if not math.isfinite(norm) or norm == 0.0:
            raise self.fail(field, "must be a non-zero finite vector")
        return vec / norm

    def check_keys(self, allowed: set[str]) -> None:
        for key in self.table:
            if key not in allowed:
                raise self.fail(key, "unknown field")


_TOP = {"name", "description", "pipe_inner_radius_mm", "start_direction", "start_normal",
        "segment", "patch", "robot"}
_STRAIGHT = {"name", "kind", "length_mm"}
_BEND = {"name", "kind", "angle_deg", "radius_mm", "plane_deg"}
_PATCH = {"segment", "start_mm", "length_mm", "center_deg", "width_deg", "friction"}


_INTEGER_PARAMS = {f.name for f in dataclasses.fields(RobotParams) if f.type in (int, "int")}


def _robot_value(reader: _Reader, key: str) -> float | int:
    """A ``[robot]`` value; integral for the integer parameters (counts per rev...)."""
    low, high = PARAM_RANGES[key]
    value = reader.number(key, minimum=low, maximum=high)
    if key not in _INTEGER_PARAMS:
        return value
    if not value.is_integer():
        raise reader.fail(key, f"expected an integer, got {value:g}")
    return int(value)


def resolve_network_path(name_or_path: str | Path) -> Path:
    """A path as given, or a bare name (``paper``) from the built-in networks folder."""
    path = Path(name_or_path)
    if path.suffix != ".toml" and not path.exists():
        builtin = NETWORKS_DIR / f"{path.name}.toml"
        if builtin.exists():
            return builtin
    return path


def load_network(name_or_path: str | Path) -> Network:
    """Read and validate a network file; every error is one :class:`NetworkFileError`."""
    path = resolve_network_path(name_or_path)
    raw = _read_toml(path)
    top = _Reader(path, "top level", raw)
    top.check_keys(_TOP)
    radius = top.number("pipe_inner_radius_mm", positive=True, maximum=MAX_PIPE_RADIUS_MM)
    direction, normal = _start_frame(top)
    tables = raw.get("segment")
    if not isinstance(tables, list) or not tables:
        raise top.fail("segment", "need at least one [[segment]] table")
    if len(tables) > MAX_SEGMENTS:
        raise top.fail("segment", f"{len(tables)} segments, more than the {MAX_SEGMENTS} a "
                       "network may have")
    segments: list[Segment] = []
    names: set[str] = set()
    s = 0.0
    for index, table in enumerate(tables):
        seg = _segment(path, top, index, table, s, radius)
        if seg.name in names:
            raise _Reader(path, f"segment {index + 1} ({seg.name})", table).fail(
                "name", f"duplicate segment name {seg.name!r}")
        names.add(seg.name)
        segments.append(seg)
        s = seg.s_end_mm
        if s > MAX_LENGTH_MM:
            raise _Reader(path, f"segment {index + 1} ({seg.name})", table).fail(
                "length_mm" if seg.kind == "straight" else "angle_deg",
                f"the network is {s:.6g} mm long up to here, more than the "
                f"{MAX_LENGTH_MM:g} mm a network may be")
    patches = _patches(path, top, raw.get("patch", []), segments)
    robot = raw.get("robot", {})
    if not isinstance(robot, dict):
        raise top.fail("robot", "expected a [robot] table")
    known = {f.name for f in dataclasses.fields(RobotParams)}
    reader = _Reader(path, "[robot]", robot)
    reader.check_keys(known)
    overrides = {key: _robot_value(reader, key) for key in robot}
    name = raw.get("name", path.stem)
    if not isinstance(name, str):
        raise top.fail("name", "expected a string")
    return Network(name, radius, segments, patches, direction, normal, source=path,
                   robot_overrides=overrides)


def _read_toml(path: Path) -> dict[str, Any]:
    try:
        size = path.stat().st_size
        if size > MAX_FILE_BYTES:
            raise NetworkFileError(f"{path}: {size} bytes, more than the {MAX_FILE_BYTES} "
                                   "a network file may have")
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise NetworkFileError(f"{path}: network file not found") from None
    except (OSError, UnicodeDecodeError) as err:
        raise NetworkFileError(f"{path}: cannot read: {err}") from None
    except tomllib.TOMLDecodeError as err:
        raise NetworkFileError(f"{path}: not valid TOML: {err}") from None


def _start_frame(top: _Reader) -> tuple[Vector, Vector]:
    """The start direction and the start normal (made orthogonal to it)."""
    direction = top.unit_vector("start_direction", (0.0, 0.0, 1.0))
    normal = top.unit_vector("start_normal", (1.0, 0.0, 0.0))
    normal = normal - direction * float(np.dot(normal, direction))
    if float(np.linalg.norm(normal)) < 1e-9:
        raise top.fail("start_normal", "must not be parallel to start_direction")
    normal /= np.linalg.norm(normal)
    return direction, normal


def _segment(path: Path, top: _Reader, index: int, table: Any, s: float,
             radius: float) -> Segment:
    """One ``[[segment]]`` table, starting at arc length ``s``."""
    if not isinstance(table, dict):
        raise top.fail("segment", f"entry {index + 1} is not a table")
    label = table.get("name", f"#{index + 1}")
    reader = _Reader(path, f"segment {index + 1} ({label})", table)
    name = reader.text("name", f"segment{index + 1}")
    kind = reader.text("kind")
    if kind == "straight":
        reader.check_keys(_STRAIGHT)
        return Segment(name, kind, s, reader.number("length_mm", minimum=MIN_SEGMENT_MM))
    if kind != "bend":
        raise reader.fail("kind", f"expected 'straight' or 'bend', got {kind!r}")
    reader.check_keys(_BEND)
    angle = reader.number("angle_deg", positive=True)
    bend_radius = reader.number("radius_mm", positive=True, maximum=MAX_BEND_RADIUS_MM)
    if bend_radius <= radius:
        raise reader.fail("radius_mm", f"bend radius {bend_radius:g} mm must exceed "
                          f"the pipe inner radius {radius:g} mm")
    plane = reader.number("plane_deg", default=0.0)
    if abs(plane) > 360.0:
        raise reader.fail("plane_deg", f"must be within -360..360 degrees, got {plane:g}")
    most = 360.0 - 2.0 * math.degrees(math.asin(radius / bend_radius))
    if angle >= most:
        raise reader.fail("angle_deg", f"a {angle:g} degree bend of radius "
                          f"{bend_radius:g} mm runs into its own pipe (radius "
                          f"{radius:g} mm): it must be below {most:.1f} degrees")
    length = math.radians(angle) * bend_radius
    if length < MIN_SEGMENT_MM:
        raise reader.fail("angle_deg", f"a {angle:g} degree bend of radius {bend_radius:g} "
                          f"mm is {length:.3g} mm long, shorter than the {MIN_SEGMENT_MM:g} "
                          "mm a segment must be")
    return Segment(name, kind, s, length, bend_radius, angle, plane)


def _patches(path: Path, top: _Reader, patch_tables: Any,
             segments: list[Segment]) -> list[WallPatch]:
    """The ``[[patch]]`` tables: wall patches of other friction on named segments."""
    if not isinstance(patch_tables, list):
        raise top.fail("patch", "expected [[patch]] tables")
    if len(patch_tables) > MAX_PATCHES:
        raise top.fail("patch", f"{len(patch_tables)} patches, more than the {MAX_PATCHES} a "
                       "network may have")
    by_name = {seg.name: seg for seg in segments}
    patches: list[WallPatch] = []
    for index, table in enumerate(patch_tables):
        if not isinstance(table, dict):
            raise top.fail("patch", f"entry {index + 1} is not a table")
        reader = _Reader(path, f"patch {index + 1}", table)
        reader.check_keys(_PATCH)
        seg_name = reader.text("segment")
        if seg_name not in by_name:
            raise reader.fail("segment", f"no segment named {seg_name!r}")
        seg = by_name[seg_name]
        start = reader.number("start_mm", minimum=0.0)
        length = reader.number("length_mm", positive=True)
        if start + length > seg.length_mm + 1e-9:
            raise reader.fail("length_mm", f"patch ends past segment {seg_name!r} "
                              f"({seg.length_mm:.2f} mm long)")
        patches.append(WallPatch(
            segment=seg_name,
            s_start_mm=seg.s_start_mm + start,
            s_end_mm=seg.s_start_mm + start + length,
            center_deg=reader.number("center_deg", default=0.0, minimum=-360.0,
                                     maximum=360.0),
            width_deg=reader.number("width_deg", positive=True, maximum=360.0),
            friction=reader.number("friction", minimum=0.0, maximum=MAX_FRICTION),
        ))
    return patches
