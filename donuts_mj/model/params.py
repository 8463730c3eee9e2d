"""Physical parameters of a DONUT module and of its simulation, read from a TOML profile.

A profile (``models/profiles/<name>.toml``) is a set of tables (geometry, mass, stiffness,
friction, numerics, sep). Every constant is written ``key = { value = ..., source = "..." }`` so
that the file itself says where each number comes from; :func:`load_profile` keeps the sources in
``Profile.sources`` (dotted key -> text).

Everything is SI; the unit is in the field name. ``Profile.validate`` refuses a value outside its
physical range with a :class:`~planners.errors.DonutsError` that names the dotted field.
"""

from __future__ import annotations

import dataclasses
import math
import sys
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

from donuts_core.constants import N_CONNECTORS
from donuts_core.errors import DonutsError

if TYPE_CHECKING:
    from donuts_mj.magnets.law import SEPParams


class ProfileError(DonutsError):
    """A parameter profile is malformed or has a value outside its physical range."""


@dataclass(frozen=True)
class Geometry:
    radius_m: float = 0.023
    board_height_m: float = 0.012
    rim_radius_m: float = 0.0015
    sep_length_m: float = 0.0125
    sep_rod_diameter_m: float = 0.003175
    end_cap_width_m: float = 0.004
    end_cap_thickness_m: float = 0.0015
    foot_radius_m: float = 0.001
    feet: int = 6
    #: length of each flexible zone along the board, centred on the polygon vertex; 0: one hinge
    #: at the vertex (a zone of zero length), the default model
    flex_zone_length_m: float = 0.0
    #: hinges per flexible zone, evenly spaced along it (1 with a zero length, >= 2 with a length)
    flex_zone_hinges: int = 1

    @property
    def hinge_radius_m(self) -> float:
        """Radius of the polygon vertices (flexible zones) whose chord midpoints lie at R."""
        return self.radius_m / math.cos(math.pi / N_CONNECTORS)

    @property
    def pitch_m(self) -> float:
        """Length of one rigid zone's chord between two flexible zones."""
        return 2.0 * self.radius_m * math.tan(math.pi / N_CONNECTORS)

    @property
    def flex_zone_reach_m(self) -> float:
        """How far (m) along each chord from the polygon vertex a flexible zone reaches: the rigid
        zone between two flexible zones is the chord less twice this (0 for the zero-length zone).

        The zone of length L bends by one pitch angle (30 deg) at rest through its n hinges, each
        turning 30/n deg, at the midpoints of n equal pieces of the board (L/n long; the half
        pieces at its ends belong to the rigid zones): a polygonal arc symmetric about the vertex's
        bisector, which cuts the corner, so the reach is a little more than L/2.
        """
        n, L = self.flex_zone_hinges, self.flex_zone_length_m
        if L <= 0.0:
            return 0.0
        piece, half_turn = L / n, math.pi / N_CONNECTORS
        step = 2.0 * half_turn / n
        # the path's chord along the bisector over 2 cos 15 deg (the chords meet at the vertex)
        along = piece * math.cos(half_turn) + piece * sum(math.cos((k - n / 2) * step) for k in range(1, n))
        return along / (2.0 * math.cos(half_turn))

    @property
    def rigid_zone_m(self) -> float:
        """Length of a rigid zone along its chord, between the flexible zones on either side."""
        return self.pitch_m - 2.0 * self.flex_zone_reach_m


@dataclass(frozen=True)
class Masses:
    module_without_battery_kg: float = 0.0209
    sep_kg: float = 0.00095
    battery_kg: float = 0.0045
    with_battery: bool = True
    battery_size_m: tuple[float, float, float] = (0.045, 0.012, 0.008)

    @property
    def board_kg(self) -> float:
        """Board, electronics and everything that is not an SEP (paper: 20.9 g - 12 x 0.95 g)."""
        return self.module_without_battery_kg - N_CONNECTORS * self.sep_kg

    @property
    def total_kg(self) -> float:
        return self.module_without_battery_kg + (self.battery_kg if self.with_battery else 0.0)


@dataclass(frozen=True)
class Stiffness:
    hinge_Nm_per_rad: float = 0.004356
    hinge_damping_Nms_per_rad: float = 4.0e-5
    stop_enabled: bool = True
    stop_timeconst_s: float = 0.01
    stop_dmin: float = 0.5
    stop_width_rad: float = 0.05


@dataclass(frozen=True)
class Friction:
    table: float = 0.3
    module: float = 0.3
    obstacle: float = 0.3


@dataclass(frozen=True)
class Numerics:
    timestep_s: float = 0.001
    integrator: str = "implicitfast"
    solver: str = "Newton"
    cone: str = "elliptic"
    iterations: int = 50
    ls_iterations: int = 20
    tolerance: float = 1e-8
    contact_timeconst_s: float = 0.0025
    contact_dampratio: float = 1.0
    contact_solimp: tuple[float, float, float] = (0.99, 0.999, 0.0005)
    max_speed_m_per_s: float = 2.0
    max_spin_rad_per_s: float = 200.0
    table_contact: str = "loaded_feet"
    foot_load_factor: float = 100.0
    impratio: float = 10.0
    foot_mass_fraction: float = 0.01
    module_dofs: str = "planar"


_SECTIONS: dict[str, type] = {
    "geometry": Geometry,
    "mass": Masses,
    "stiffness": Stiffness,
    "friction": Friction,
    "numerics": Numerics,
}

#: The most hinges one flexible zone may be split into (geometry.flex_zone_hinges).
MAX_FLEX_ZONE_HINGES = 8
#: Feet a module can stand on, evenly spaced over its 12 rigid zones.
FEET_CHOICES = (3, 4, 6, 12)
_INTEGRATORS = ("Euler", "RK4", "implicit", "implicitfast")
_SOLVERS = ("PGS", "CG", "Newton")
_CONES = ("pyramidal", "elliptic")
#: numerics.table_contact (donuts_mj.model.module.TableLoad)
TABLE_CONTACTS = ("loaded_feet", "shared")
#: numerics.module_dofs: the root joints of a module (donuts_mj.model.module.render_module_xml).
#: "planar": slide x, y and yaw (and z on the shared table); "free": also z, pitch and roll, the
#: structural candidate "free modules" of docs/bench_inference.md (needs the shared table).
MODULE_DOFS = ("planar", "free")


#: Written into the source of a CALIBRATED constant whose calibration found no point consistent
#: with its data (``donuts calibrate bench``): the value is the best found, not a fit.
NOT_PLAUSIBLE = "NOT plausible"


@dataclass(frozen=True)
class Profile:
    """All physical constants of one module type and of the simulation (SI units)."""

    name: str = "nominal"
    geometry: Geometry = field(default_factory=Geometry)
    mass: Masses = field(default_factory=Masses)
    stiffness: Stiffness = field(default_factory=Stiffness)
    friction: Friction = field(default_factory=Friction)
    numerics: Numerics = field(default_factory=Numerics)
    #: The [sep] table as read, passed to ``donuts_mj.magnets.law.SEPParams(**sep)`` by :meth:`sep_params`.
    sep: Mapping[str, Any] = field(default_factory=dict)
    #: dotted key -> where the number comes from (paper section, datasheet, calibrated, assumed).
    sources: Mapping[str, str] = field(default_factory=dict, compare=False)

    def not_plausible(self) -> tuple[str, ...]:
        """The dotted keys whose source marks them :data:`NOT_PLAUSIBLE`, sorted."""
        return tuple(sorted(k for k, src in self.sources.items() if NOT_PLAUSIBLE in src))

    def sep_params(self) -> SEPParams:
        """The SEP force-law parameters as ``donuts_mj.magnets.law.SEPParams`` (imported lazily)."""
        from donuts_mj.magnets.law import SEPParams

        known = _sep_defaults()
        unknown = sorted(set(self.sep) - set(known))
        if unknown:
            raise ProfileError(
                f"profile {self.name!r}: unknown parameter sep.{unknown[0]}; sep has: {', '.join(sorted(known))}"
            )
        try:
            return SEPParams(**dict(self.sep))  # validates itself
        except DonutsError as exc:  # name the field as a profile or --set does
            raise ProfileError(f"profile {self.name!r}: {str(exc).replace('SEPParams.', 'parameter sep.')}") from None

    def with_overrides(self, overrides: Mapping[str, Any]) -> Profile:
        """A copy with dotted keys replaced, e.g. ``{"friction.table": 0.2}``; validated exactly as a
        profile file is (known names only, finite values in their physical ranges)."""
        changes: dict[str, dict[str, Any]] = {}
        sep = dict(self.sep)
        sep_defaults = _sep_defaults()
        for key, value in overrides.items():
            section, _, name = key.partition(".")
            if section == "sep" and name:
                if name not in sep_defaults:
                    raise ProfileError(f"unknown parameter {key!r}; sep has: {', '.join(sorted(sep_defaults))}")
                sep[name] = _coerce(key, sep.get(name, sep_defaults[name]), value)
                continue
            if section not in _SECTIONS or not name:
                raise ProfileError(
                    f"unknown parameter {key!r} (expected section.field, sections: {', '.join([*_SECTIONS, 'sep'])})"
                )
            cls = _SECTIONS[section]
            names = {f.name for f in dataclasses.fields(cls)}
            if name not in names:
                raise ProfileError(f"unknown parameter {key!r}; {section} has: {', '.join(sorted(names))}")
            changes.setdefault(section, {})[name] = _coerce(key, getattr(getattr(self, section), name), value)
        new = dataclasses.replace(
            self,
            sep=sep,
            **{s: dataclasses.replace(getattr(self, s), **kv) for s, kv in changes.items()},
        )
        new.validate()
        return new

    def validate(self) -> None:
        """Raise :class:`ProfileError` naming the first field outside its physical range.

        Every number must be finite (an ``inf`` or ``nan`` from a file or ``--set`` is refused by
        name), every tuple must have its length, and the [sep] table must make valid
        ``SEPParams`` (its own ranges, ``donuts_mj.magnets.law.SEPParams.validate``).
        """
        for section in _SECTIONS:
            table = getattr(self, section)
            for fld in dataclasses.fields(table):
                _require_finite(f"{section}.{fld.name}", getattr(table, fld.name), getattr(type(table)(), fld.name))
        g, m, s, f, n = self.geometry, self.mass, self.stiffness, self.friction, self.numerics
        positive = {
            "geometry.radius_m": g.radius_m,
            "geometry.board_height_m": g.board_height_m,
            "geometry.rim_radius_m": g.rim_radius_m,
            "geometry.sep_length_m": g.sep_length_m,
            "geometry.sep_rod_diameter_m": g.sep_rod_diameter_m,
            "geometry.end_cap_width_m": g.end_cap_width_m,
            "geometry.end_cap_thickness_m": g.end_cap_thickness_m,
            "geometry.foot_radius_m": g.foot_radius_m,
            "mass.module_without_battery_kg": m.module_without_battery_kg,
            "mass.sep_kg": m.sep_kg,
            "mass.battery_kg": m.battery_kg,
            "stiffness.hinge_Nm_per_rad": s.hinge_Nm_per_rad,
            "stiffness.stop_timeconst_s": s.stop_timeconst_s,
            "stiffness.stop_width_rad": s.stop_width_rad,
            "numerics.timestep_s": n.timestep_s,
            "numerics.tolerance": n.tolerance,
            "numerics.contact_timeconst_s": n.contact_timeconst_s,
            "numerics.contact_dampratio": n.contact_dampratio,
            "numerics.max_speed_m_per_s": n.max_speed_m_per_s,
            "numerics.max_spin_rad_per_s": n.max_spin_rad_per_s,
        }
        for key, value in positive.items():
            _require(key, value, value > 0.0, "must be > 0")
        # Upper bounds: each is far beyond any module or simulation this model describes, so that
        # only a typo (or 1e308) meets it, and each says why (one line naming the constant, its
        # bound and the reason). Checked before the relations below, which would blame another
        # constant for a value that is absurd on its own (timestep_s = 1e6 against the contact's
        # time constant). The lengths' relations to the radius bound the other geometry.
        at_most = [
            # 20 x the hardware's 23 mm: the SEP law (tables and dipole) is made for mm gaps
            ("geometry.radius_m", g.radius_m, 0.5, "20 x the hardware's 23 mm; the SEP law is for mm gaps"),
            ("geometry.board_height_m", g.board_height_m, 0.25, "20 x the hardware's 12 mm board"),
            # parts of one module are smaller than the module
            ("geometry.sep_rod_diameter_m", g.sep_rod_diameter_m, g.radius_m, "geometry.radius_m (part of the ring)"),
            ("geometry.end_cap_thickness_m", g.end_cap_thickness_m, g.radius_m, "geometry.radius_m (part of the ring)"),
            ("geometry.foot_radius_m", g.foot_radius_m, g.radius_m, "geometry.radius_m (a foot under the ring)"),
            # 500 x the paper's 20.9 g and 4.5 g: SEPs of at most 25 N could not move it (law.py bound)
            ("mass.module_without_battery_kg", m.module_without_battery_kg, 10.0, "500 x the paper's 20.9 g"),
            ("mass.battery_kg", m.battery_kg, 10.0, "2000 x the paper's 4.5 g battery"),
            # 2000 x the measured k_s (4.4 mN m/rad); a stiffer hinge is a rigid ring
            ("stiffness.hinge_Nm_per_rad", s.hinge_Nm_per_rad, 10.0, "2000 x the measured 4.4 mN m/rad"),
            ("stiffness.hinge_damping_Nms_per_rad", s.hinge_damping_Nms_per_rad, 1.0, "25 000 x the assumed 40 uN m s"),
            # a joint limit softer than 1 s holds nothing within a 75 ms pulse
            ("stiffness.stop_timeconst_s", s.stop_timeconst_s, 1.0, "1 s (13 x a 75 ms pulse)"),
            # one flexible zone bends at most a zone's 30 degrees
            ("stiffness.stop_width_rad", s.stop_width_rad, math.pi / 6, "pi/6, one zone's 30 degrees"),
            # a 75 ms pulse needs several steps
            ("numerics.timestep_s", n.timestep_s, 0.01, "0.01 s (a 75 ms pulse needs several steps)"),
            ("numerics.tolerance", n.tolerance, 0.01, "0.01 (the solver would stop before it starts)"),
            # softer than 1 s, a contact lets a module sink through the table within a pulse
            ("numerics.contact_timeconst_s", n.contact_timeconst_s, 1.0, "1 s (13 x a 75 ms pulse)"),
            ("numerics.contact_dampratio", n.contact_dampratio, 100.0, "100 (MuJoCo: 1 is critical damping)"),
            # the blow-up guard: modules move at mm/s to cm/s
            ("numerics.max_speed_m_per_s", n.max_speed_m_per_s, 1000.0, "1000 m/s (a blow-up guard that never fires)"),
            ("numerics.max_spin_rad_per_s", n.max_spin_rad_per_s, 1e5, "1e5 rad/s (a blow-up guard that never fires)"),
            # the solver's work per step grows with these; the defaults are 50 and 20
            ("numerics.iterations", n.iterations, 10_000, "10 000 (200 x the default 50)"),
            ("numerics.ls_iterations", n.ls_iterations, 1_000, "1000 (50 x the default 20)"),
        ]
        for key, value, high, why in at_most:
            _require(key, value, value <= high, f"must be <= {high:g}: {why}")
        for i, size in enumerate(m.battery_size_m):
            _require(f"mass.battery_size_m[{i}]", size, size > 0.0, "must be > 0")
        # The battery stands upright at the centre (donuts_mj.model.module): its cross-section
        # (width x thickness) must fit inside the ring, its length stand within the module's reach.
        _, width, thick = m.battery_size_m
        _require(
            "mass.battery_size_m",
            list(m.battery_size_m),
            math.hypot(width, thick) / 2.0 < g.radius_m and m.battery_size_m[0] <= 4.0 * g.radius_m,
            "must be [length, width, thickness] with the cross-section inside the ring "
            "(half-diagonal < geometry.radius_m) and the length <= 4 x geometry.radius_m",
        )
        nonneg = {
            "stiffness.hinge_damping_Nms_per_rad": s.hinge_damping_Nms_per_rad,
            "friction.table": f.table,
            "friction.module": f.module,
            "friction.obstacle": f.obstacle,
        }
        for key, value in nonneg.items():
            _require(key, value, value >= 0.0, "must be >= 0")
        for key, value in {
            "friction.table": f.table,
            "friction.module": f.module,
            "friction.obstacle": f.obstacle,
        }.items():
            _require(key, value, value <= 3.0, "must be <= 3 (no real surface pair has mu > 3)")
        _require(
            "mass.module_without_battery_kg",
            m.module_without_battery_kg,
            m.board_kg > 0.0,
            f"must exceed {N_CONNECTORS} x mass.sep_kg = {N_CONNECTORS * m.sep_kg:g} kg",
        )
        _require(
            "geometry.sep_length_m",
            g.sep_length_m,
            g.sep_length_m < g.radius_m,
            "must be shorter than geometry.radius_m (SEPs are mounted radially)",
        )
        _require("geometry.rim_radius_m", g.rim_radius_m, g.rim_radius_m < 0.25 * g.radius_m, "must be < R/4")
        _require(
            "geometry.end_cap_width_m",
            g.end_cap_width_m,
            g.end_cap_width_m < g.pitch_m,
            "must be narrower than one rigid zone (the pitch)",
        )
        _require(
            "geometry.flex_zone_length_m",
            g.flex_zone_length_m,
            g.flex_zone_length_m >= 0.0,
            "must be >= 0 (0: one hinge at the polygon vertex)",
        )
        _require(
            "geometry.flex_zone_hinges",
            g.flex_zone_hinges,
            1 <= g.flex_zone_hinges <= MAX_FLEX_ZONE_HINGES,
            f"must be in [1, {MAX_FLEX_ZONE_HINGES}] (the ring's joints grow 12 x with it; "
            f"{MAX_FLEX_ZONE_HINGES} hinges already bend a zone as a continuous board)",
        )
        if g.flex_zone_length_m == 0.0:
            _require(
                "geometry.flex_zone_hinges",
                g.flex_zone_hinges,
                g.flex_zone_hinges == 1,
                "must be 1 when geometry.flex_zone_length_m = 0 (a zone of zero length is one hinge at the vertex)",
            )
        else:
            _require(
                "geometry.flex_zone_hinges",
                g.flex_zone_hinges,
                g.flex_zone_hinges >= 2,
                f"must be >= 2 when geometry.flex_zone_length_m = {g.flex_zone_length_m:g} > 0 "
                "(one hinge is the zero-length zone at the vertex)",
            )
            longest = g.flex_zone_length_m * (g.pitch_m - g.end_cap_width_m) / max(g.pitch_m - g.rigid_zone_m, 1e-300)
            _require(
                "geometry.flex_zone_length_m",
                g.flex_zone_length_m,
                g.rigid_zone_m >= g.end_cap_width_m,
                f"must be <= {longest:.6g} m with {g.flex_zone_hinges} hinges: the rigid zone between two "
                f"flexible zones (pitch {g.pitch_m * 1e3:.2f} mm less the zones' reach) must hold the "
                f"{g.end_cap_width_m * 1e3:g} mm end cap (geometry.end_cap_width_m)",
            )
        _require(
            "geometry.feet",
            g.feet,
            g.feet in FEET_CHOICES,
            f"must be one of {FEET_CHOICES} (feet on every 12/feet-th rigid zone, evenly spaced)",
        )
        _require("stiffness.stop_dmin", s.stop_dmin, 0.0 < s.stop_dmin < 0.95, "must be in (0, 0.95)")
        _require("numerics.iterations", n.iterations, n.iterations >= 1, "must be >= 1")
        _require("numerics.ls_iterations", n.ls_iterations, n.ls_iterations >= 1, "must be >= 1")
        _require("numerics.integrator", n.integrator, n.integrator in _INTEGRATORS, f"must be one of {_INTEGRATORS}")
        _require("numerics.solver", n.solver, n.solver in _SOLVERS, f"must be one of {_SOLVERS}")
        _require("numerics.cone", n.cone, n.cone in _CONES, f"must be one of {_CONES}")
        _require(
            "numerics.table_contact",
            n.table_contact,
            n.table_contact in TABLE_CONTACTS,
            f"must be one of {TABLE_CONTACTS}",
        )
        _require("numerics.module_dofs", n.module_dofs, n.module_dofs in MODULE_DOFS, f"must be one of {MODULE_DOFS}")
        # A loaded foot carries a fixed share of the weight through a module that cannot rise or tip;
        # a module free to pitch and roll must stand on the table through its own joints.
        _require(
            "numerics.module_dofs",
            n.module_dofs,
            n.module_dofs == "planar" or n.table_contact == "shared",
            "needs numerics.table_contact = 'shared' (the loaded feet carry a planar module; "
            "docs/physics_model.md, table contact)",
        )
        # Below ~100 a foot sliding at 1.5 mu m g or spinning at 20 rad/s leaves the table (the
        # lift of MuJoCo's convex contact scales with the written coefficient mu / factor).
        _require(
            "numerics.foot_load_factor", n.foot_load_factor, 1.0 <= n.foot_load_factor <= 1e4, "must be in [1, 1e4]"
        )
        _require(
            "numerics.foot_mass_fraction",
            n.foot_mass_fraction,
            0.0 < n.foot_mass_fraction <= 0.1,
            "must be in (0, 0.1] (the feet's share of the module mass, taken out of the board's)",
        )
        _require("numerics.impratio", n.impratio, 1.0 <= n.impratio <= 1e3, "must be in [1, 1000]")
        # Soft contacts need their time constant to span at least two steps (MuJoCo's own rule).
        _require(
            "numerics.contact_timeconst_s",
            n.contact_timeconst_s,
            n.contact_timeconst_s >= 2.0 * n.timestep_s,
            "must be >= 2 x numerics.timestep_s",
        )
        _require(
            "stiffness.stop_timeconst_s",
            s.stop_timeconst_s,
            s.stop_timeconst_s >= 2.0 * n.timestep_s,
            "must be >= 2 x numerics.timestep_s",
        )
        d0, d1, width = n.contact_solimp
        _require(
            "numerics.contact_solimp",
            n.contact_solimp,
            0.0 < d0 <= d1 < 1.0 and width > 0.0,
            "must be [dmin, dmax, width] with 0 < dmin <= dmax < 1, width > 0",
        )
        self.sep_params()  # the [sep] table: known names, finite values, SEPParams' own ranges


def _require(key: str, value: Any, ok: bool, rule: str) -> None:
    if not ok:
        raise ProfileError(f"parameter {key} = {value!r} {rule}")


def _require_finite(key: str, value: Any, default: Any) -> None:
    """A number (or tuple of numbers) that is finite, with the default's type and length."""
    if isinstance(default, tuple):
        if not isinstance(value, tuple) or len(value) != len(default):
            raise ProfileError(f"parameter {key} = {value!r} must be {len(default)} numbers")
        for i, v in enumerate(value):
            _require_finite(f"{key}[{i}]", v, default[i])
        return
    if isinstance(default, (bool, str)):
        return
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ProfileError(f"parameter {key} = {value!r} must be a number")
    if not math.isfinite(value):
        raise ProfileError(f"parameter {key} = {value!r} must be finite")


def _sep_defaults() -> dict[str, Any]:
    """The names and default values of ``SEPParams`` (the keys a [sep] table may hold)."""
    from donuts_mj.magnets.law import SEPParams

    return {f.name: f.default for f in dataclasses.fields(SEPParams)}


def _coerce(key: str, current: Any, value: Any) -> Any:
    """Convert an override (often a string from the command line) to the type of the field."""
    try:
        if isinstance(current, bool):
            if isinstance(value, str):
                if value.lower() in ("true", "1", "yes"):
                    return True
                if value.lower() in ("false", "0", "no"):
                    return False
                raise ValueError(value)
            return bool(value)
        if isinstance(current, int):
            return int(value)
        if isinstance(current, float):
            return float(value)
        if isinstance(current, tuple):
            items = value.split(",") if isinstance(value, str) else list(value)
            out = tuple(float(v) for v in items)
            if len(out) == len(current):
                return out
            raise TypeError(f"expected {len(current)} comma-separated numbers")
        return str(value)
    except (TypeError, ValueError, OverflowError):
        what = f"{len(current)} comma-separated numbers" if isinstance(current, tuple) else type(current).__name__
        raise ProfileError(f"parameter {key}: cannot read {value!r} as {what}") from None


def profile_from_mapping(raw: Mapping[str, Any], name: str = "custom") -> Profile:
    """Build and validate a :class:`Profile` from the parsed TOML (``{section: {key: {value, source}}}``)."""
    sources: dict[str, str] = {}
    sections: dict[str, Any] = {}
    for section, table in raw.items():
        if not isinstance(table, Mapping):
            raise ProfileError(f"profile {name!r}: top-level key {section!r} must be a table")
        values: dict[str, Any] = {}
        for key, entry in table.items():
            dotted = f"{section}.{key}"
            if not (isinstance(entry, Mapping) and "value" in entry and "source" in entry):
                raise ProfileError(f'profile {name!r}: {dotted} must be {{ value = ..., source = "..." }}')
            if not str(entry["source"]).strip():
                raise ProfileError(f"profile {name!r}: {dotted} has an empty source")
            values[key] = entry["value"]
            sources[dotted] = str(entry["source"])
        sections[section] = values
    unknown = set(sections) - set(_SECTIONS) - {"sep"}
    if unknown:
        raise ProfileError(f"profile {name!r}: unknown section(s) {sorted(unknown)}")
    kwargs: dict[str, Any] = {}
    for section, cls in _SECTIONS.items():
        values = sections.get(section, {})
        known = {f.name: f for f in dataclasses.fields(cls)}
        for key in values:
            if key not in known:
                raise ProfileError(f"profile {name!r}: unknown parameter {section}.{key}")
        defaults = cls()
        kwargs[section] = cls(**{k: _coerce(f"{section}.{k}", getattr(defaults, k), v) for k, v in values.items()})
    profile = Profile(name=name, sep=dict(sections.get("sep", {})), sources=sources, **kwargs)
    profile.validate()
    # A profile states every table: an empty or partial file is not silently the built-in defaults.
    missing = [sec for sec in (*_SECTIONS, "sep") if not sections.get(sec)]
    if missing:
        raise ProfileError(
            f"profile {name!r} is empty: it defines no parameters (copy models/profiles/nominal.toml and edit it)"
            if len(missing) == len(_SECTIONS) + 1
            else f"profile {name!r} lacks the table(s) {', '.join(f'[{m}]' for m in missing)}; a profile "
            "states every table (copy models/profiles/nominal.toml and edit it)"
        )
    return profile


def load_profile(name_or_path: str | Path = "nominal") -> Profile:
    """Read ``models/profiles/<name>.toml`` (installed as ``donuts_mj.models``) or a TOML file path."""
    text_path = Path(name_or_path)
    if text_path.suffix == ".toml" or text_path.exists():
        if not text_path.is_file():
            raise ProfileError(f"profile file {str(text_path)!r} not found")
        data = text_path.read_bytes()
        name = text_path.stem
    else:
        name = str(name_or_path)
        res = resources.files("donuts_mj.models").joinpath("profiles").joinpath(f"{name}.toml")
        if not res.is_file():
            available = sorted(
                p.name[:-5]
                for p in resources.files("donuts_mj.models").joinpath("profiles").iterdir()
                if p.name.endswith(".toml")
            )
            raise ProfileError(f"unknown profile {name!r}; available: {', '.join(available)}")
        data = res.read_bytes()
    try:
        raw = tomllib.loads(data.decode("utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ProfileError(f"profile {name!r} is not valid TOML: {exc}") from exc
    except UnicodeDecodeError as exc:
        raise ProfileError(f"profile {name!r} is not a text file (byte {exc.start} is not UTF-8)") from None
    return profile_from_mapping(raw, name=name)


def render_profile(base: str, values: Mapping[str, Any], source: Callable[[str, str], str], header: str) -> str:
    """The TOML text of a new profile: shipped profile ``base`` with ``values`` (dotted key -> value)
    substituted, each with the source ``source(key, old value as written)``, under ``header``.

    The base's own comments and layout are kept (its leading comment block is replaced by
    ``header``); a key the base does not have is refused. The result loads with :func:`load_profile`.
    """
    import re

    text = resources.files("donuts_mj.models").joinpath("profiles").joinpath(f"{base}.toml").read_text()
    pending = dict(values)
    section = None
    lines = []
    body_started = False
    for line in text.splitlines():
        head = re.match(r"^\[(\w+)\]", line)
        if head:
            section = head.group(1)
            body_started = True
        if not body_started and line.startswith("#"):
            continue  # the base's header comment
        kv = re.match(r"^(\w+) = \{ value = (.*?), source = \"(.*)\" \}$", line)
        if kv and f"{section}.{kv.group(1)}" in pending:
            key = f"{section}.{kv.group(1)}"
            value = pending.pop(key)
            text_value = (
                f'"{value}"'
                if isinstance(value, str)
                else repr(value).lower()
                if isinstance(value, bool)
                else repr(value)
            )
            src = source(key, kv.group(2)).replace('"', "'")
            line = f'{kv.group(1)} = {{ value = {text_value}, source = "{src}" }}'
        lines.append(line)
    if pending:
        raise ProfileError(f"profile {base!r} has no parameter(s) {sorted(pending)} to set")
    out = header.rstrip() + "\n" + "\n".join(lines).lstrip("\n") + "\n"
    tomllib.loads(out)  # valid TOML, or a bug here
    return out
