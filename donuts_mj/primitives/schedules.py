"""The three DONUT motion primitives of paper section 3.2 as data: SEP pulse schedules.

A primitive is a list of :class:`PulseEvent` (when, which module — the ``mover`` or its ``pivot`` —,
which SEPs in that module's own numbering, which kind of pulse, how many) plus the initial
magnetisation of both modules and what the kinematic model expects at the end.

Scene convention (``donuts_mj.primitives.trial`` builds it): the pivot sits at the origin with orientation 0,
the mover at 2R on +x with orientation 0, so pivot SEP 0 touches mover SEP 6. Every move goes
counter-clockwise (CCW) about the pivot: the kinematic target (``planners.world``,
``Move(mover, pivot, CCW)``) is the mover centre at 2R, 30 deg.

The paper's four-place arrays ``[a1-a2-a3-a4; b1-b2-b3-b4]`` (mover; neighbour) name four SEPs of
each module around the contact, "connected between locations 2" at the start. Which physical SEPs
they are is the *reading* (``docs/primitives.md`` has the diagram and the reasons):

``roll``      (reading A, chosen) facing arrays: neighbour places 1..4 = pivot SEPs 11, 0, 1, 2
              (CCW on the pivot), mover places 1..4 = mover SEPs 7, 6, 5, 4 (the ones facing
              them, CW on the mover). Place 3 on both = the pair that touches after the mover
              ROLLS 30 deg about the pivot: the contact advances one SEP on both modules and the
              mover turns +60 deg.
``same-sep``  (reading B, the original simulator's magnet-ID map, SPEC 1.4) the mover keeps the
              SEP that touches the pivot (mover SEP 6 ends on pivot SEP 1) and turns +30 deg.
              The paper's place arrays cannot express it (place 3 changes the mover's SEP), so
              only the gear-like move exists in this reading.
``translate`` (reading C) both arrays in each module's own CCW order: mover places 1..4 = mover
              SEPs 5, 6, 7, 8. Place 3 on both = pivot SEP 1 with mover SEP 7, which meet when
              the mover orbits 30 deg WITHOUT turning.

Charge counts follow the paper's own arithmetic: five charges flip or fully polarise an SEP, one
turns it off (section 3.1), so rotation-translation = 5 + 5 = 10 (the paper: 10), on-axis rotation
= 1 + 5 + 5 = 11 (the paper: "a total of 11 capacitor bank charges"), the gear-like move designed
here = 5 + 5 + 1 = 11 (paper 3.7: 11).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field

from donuts_core.constants import (
    BANK_VOLTAGE_V,
    BATTERY_CHARGES,
    CAPACITANCE_F,
    CHARGES_TO_FLIP,
    CHARGES_TO_OFF,
    PULSE_S,
)
from donuts_core.errors import DonutsError
from donuts_mj.magnets.law import NORTH, OFF, SOUTH

MOVER, PIVOT = "mover", "pivot"
ROLES = (MOVER, PIVOT)

READINGS = ("roll", "same-sep", "translate")
PRIMITIVES = ("rotation", "rotation-translation", "gear")
GEAR_VARIANTS = ("sequential", "sync", "repel", "sync-repel")
# on-axis rotation: where the facing arrays line up place to place (docs/primitives.md section 0.2)
ROTATION_VARIANTS = ("aligned-end", "aligned-start")

_LETTER = {"N": NORTH, "S": SOUTH, "O": OFF}
_LEVEL = {NORTH: 1.0, SOUTH: -1.0, OFF: 0.0}

# Paper place (1..4) -> SEP index, per reading. Neighbour (pivot) places are the same in every reading.
PIVOT_PLACES = (11, 0, 1, 2)
MOVER_PLACES = {"roll": (7, 6, 5, 4), "translate": (5, 6, 7, 8)}


@dataclass(frozen=True)
class PulseEvent:
    """``count`` capacitor-bank pulses of ``kind`` into ``seps`` of the ``role`` module, from ``time_s``."""

    time_s: float
    role: str  # MOVER or PIVOT
    seps: tuple[int, ...]  # the module's own SEP numbering (0..11, SEP k at theta + k*30 deg)
    kind: int  # NORTH, SOUTH, OFF
    count: int

    def to_json(self) -> dict:
        return {
            "time_s": self.time_s,
            "role": self.role,
            "seps": list(self.seps),
            "kind": {NORTH: "N", SOUTH: "S", OFF: "O"}[self.kind],
            "count": self.count,
        }


@dataclass(frozen=True)
class Primitive:
    """One physical move: initial SEP states, the pulse schedule, and the kinematic expectation.

    ``expected_orbit_deg``: change of the mover's polar angle about the pivot (CCW positive);
    ``expected_turn_deg``: change of the mover's orientation; ``expected_contact``: (pivot SEP,
    mover SEP) touching at the end.
    """

    name: str
    reading: str
    variant: str
    initial: Mapping[str, Mapping[int, float]]  # role -> {sep: level}
    events: tuple[PulseEvent, ...]
    expected_orbit_deg: float
    expected_turn_deg: float
    expected_contact: tuple[int, int]
    settle_s: float = 0.6
    ramp: bool = True
    description: str = ""
    sequence: tuple[str, ...] = field(default=())  # the paper-style states, for the docs
    #: (role, SEP) of every place the paper leaves free ("X", any state) in the first state, in the
    #: arrays' order (the mover's places left to right, then the pivot's); they start off
    free_places: tuple[tuple[str, int], ...] = field(default=())

    @property
    def schedule_end_s(self) -> float:
        """Latest end of the schedule if every module's bank runs its pulses back to back."""
        busy = {r: 0.0 for r in ROLES}
        for e in sorted(self.events, key=lambda e: e.time_s):
            start = max(e.time_s, busy[e.role])
            busy[e.role] = start + e.count * PULSE_S
        return max(busy.values())

    @property
    def duration_s(self) -> float:
        return self.schedule_end_s + self.settle_s

    def charges(self) -> dict[str, int]:
        """Capacitor-bank charges per module (one pulse into several SEPs at once is one charge)."""
        out = {r: 0 for r in ROLES}
        for e in self.events:
            out[e.role] += e.count
        return out

    @property
    def total_charges(self) -> int:
        return sum(self.charges().values())

    def energy_J(self, C: float = CAPACITANCE_F, V: float = BANK_VOLTAGE_V) -> dict[str, float]:
        """Energy per module, 0.5 C V^2 per charge (paper 3.7)."""
        return {r: 0.5 * C * V * V * n for r, n in self.charges().items()}

    def moves_per_battery(self, role: str = MOVER) -> float:
        """Moves one battery (about 6000 charges, paper 3.7) pays for, for the given module."""
        n = self.charges()[role]
        return float("inf") if n == 0 else BATTERY_CHARGES / n

    def initial_levels(self) -> dict[str, list[float]]:
        out = {}
        for r in ROLES:
            lv = [0.0] * 12
            for k, v in self.initial.get(r, {}).items():
                lv[int(k)] = float(v)
            out[r] = lv
        return out

    def final_levels(self) -> dict[str, list[float]]:
        """The SEP levels once every pulse has taken full effect (the schedule's static end state)."""
        out = self.initial_levels()
        for e in sorted(self.events, key=lambda e: e.time_s):
            for k in e.seps:
                out[e.role][k] = _LEVEL[e.kind]
        return out

    def scaled(self, time_scale: float = 1.0, settle_s: float | None = None, ramp: bool | None = None) -> Primitive:
        """The same schedule with every start time multiplied by ``time_scale`` (>= 1 spaces it out)."""
        if time_scale <= 0:
            raise DonutsError(f"time_scale must be > 0, got {time_scale}")
        ev = tuple(dataclasses.replace(e, time_s=e.time_s * time_scale) for e in self.events)
        return dataclasses.replace(
            self,
            events=ev,
            settle_s=self.settle_s if settle_s is None else settle_s,
            ramp=self.ramp if ramp is None else ramp,
        )

    def with_last_charges(self, count: int) -> Primitive:
        """The same schedule with its last pulse event (the latest start) stopped after ``count``
        charges (1 to its own count): a switch left part-way."""
        if not self.events:
            raise DonutsError(f"{self.name} has no pulse event to stop")
        last = max(range(len(self.events)), key=lambda i: (self.events[i].time_s, i))
        ev = self.events[last]
        if isinstance(count, bool) or not isinstance(count, int) or not 1 <= count <= ev.count:
            raise DonutsError(
                f"the last pulse event of {self.name} has {ev.count} charges; cannot stop it after {count!r}"
            )
        events = list(self.events)
        events[last] = dataclasses.replace(ev, count=count)
        return dataclasses.replace(self, events=tuple(events))

    def with_free_places(self, letters: str) -> Primitive:
        """The same schedule with the places the paper leaves free ("X corresponds to any state",
        3.2) started in the states ``letters`` (N, S or O, one per place in :attr:`free_places`'
        order, e.g. "OOSO" for the rotation-translation's mover places 1, 4 and pivot places 1, 4).
        The schedule never switches them."""
        if not self.free_places:
            raise DonutsError(f"{self.name} leaves no place free (its sequence has no X)")
        text = str(letters).strip().upper()
        if len(text) != len(self.free_places) or any(ch not in _LETTER for ch in text):
            raise DonutsError(
                f"free places of {self.name}: give {len(self.free_places)} letters of N, S, O "
                f"(mover places first, then the pivot's), got {letters!r}"
            )
        initial = {role: dict(levels) for role, levels in self.initial.items()}
        for (role, sep), ch in zip(self.free_places, text, strict=True):
            initial.setdefault(role, {})[sep] = _LEVEL[_LETTER[ch]]
        return dataclasses.replace(self, initial=initial)

    def to_json(self) -> dict:
        return {
            "name": self.name,
            "reading": self.reading,
            "variant": self.variant,
            "initial": {r: {str(k): v for k, v in m.items()} for r, m in self.initial.items()},
            "events": [e.to_json() for e in self.events],
            "charges": self.charges(),
            "total_charges": self.total_charges,
            "energy_J": self.energy_J(),
            "expected_orbit_deg": self.expected_orbit_deg,
            "expected_turn_deg": self.expected_turn_deg,
            "expected_contact": list(self.expected_contact),
            "duration_s": self.duration_s,
            "ramp": self.ramp,
            "sequence": list(self.sequence),
            "free_places": [[role, sep] for role, sep in self.free_places],
            "description": self.description,
        }


# ------------------------------------------------------------------------------------------------
# Paper sequences -> events
# ------------------------------------------------------------------------------------------------


def _parse_state(text: str) -> tuple[str, str]:
    """'S-O-N-N; N-S-S-N' -> ('SONN', 'NSSN')."""
    a, b = (p.strip().replace("-", "") for p in text.split(";"))
    if len(a) != 4 or len(b) != 4:
        raise DonutsError(f"bad place array {text!r}")
    return a, b


def _from_sequence(
    name: str,
    reading: str,
    states: tuple[str, ...],
    expected: tuple[float, float, tuple[int, int]],
    description: str,
    gap_s: float = 0.15,
    mover_places: tuple[int, ...] | None = None,
    variant: str = "paper",
) -> Primitive:
    """Events that take the modules through the paper's place arrays, one state after the other.

    Step k's changes start when step k-1's pulses have ended plus ``gap_s``. A place going to N or S
    gets :data:`CHARGES_TO_FLIP` charges, to O one charge; X means "any state" and is left alone
    (initially off; :meth:`Primitive.with_free_places` chooses their states). ``mover_places``:
    the mover SEP of each place (default: the reading's map).
    """
    mover_places = MOVER_PLACES[reading] if mover_places is None else tuple(mover_places)
    first_m, first_p = _parse_state(states[0])
    initial: dict[str, dict[int, float]] = {MOVER: {}, PIVOT: {}}
    free: list[tuple[str, int]] = []
    for places, letters, role in ((mover_places, first_m, MOVER), (PIVOT_PLACES, first_p, PIVOT)):
        for sep, ch in zip(places, letters, strict=True):
            if ch == "X":
                free.append((role, sep))
            else:
                initial[role][sep] = _LEVEL[_LETTER[ch]]
    events: list[PulseEvent] = []
    t = 0.2  # s: let the bonded pair settle first
    prev = (first_m, first_p)
    for st in states[1:]:
        cur = _parse_state(st)
        step_end = t
        for role, places, old, new in ((MOVER, mover_places, prev[0], cur[0]), (PIVOT, PIVOT_PLACES, prev[1], cur[1])):
            start = t
            for sep, a, b in zip(places, old, new, strict=True):
                if a == b or b == "X":
                    continue
                kind = _LETTER[b]
                count = CHARGES_TO_OFF if kind == OFF else CHARGES_TO_FLIP
                events.append(PulseEvent(round(start, 6), role, (sep,), kind, count))
                start += count * PULSE_S
            step_end = max(step_end, start)
        t = step_end + gap_s
        prev = cur
    orbit, turn, contact = expected
    return Primitive(
        name,
        reading,
        variant,
        initial,
        tuple(events),
        orbit,
        turn,
        contact,
        description=description,
        sequence=states,
        free_places=tuple(free),
    )


ROTATION_SEQUENCE = ("S-O-N-N; N-S-S-N", "S-O-O-N; N-S-S-N", "S-N-O-N; N-S-S-N", "S-N-S-N; N-S-S-N")
ROT_TRANS_SEQUENCE = ("X-N-S-X; X-S-S-X", "X-N-N-X; X-S-S-X", "X-S-N-X; X-S-S-X")


def rotation_mover_places(reading: str = "roll", variant: str = "aligned-end") -> tuple[int, ...]:
    """The mover SEP of each of the rotation's places 1..4 (the SEP identities the arrays switch).

    ``aligned-start``: the reading's map (place 2 on the contact); ``aligned-end``: every place one
    pitch further round, so that place 3 is on the contact at the start and place 2 after the turn.
    """
    places = MOVER_PLACES[reading]
    if variant == "aligned-start":
        return tuple(places)
    step = places[0] - places[1]
    return tuple((k + step) % 12 for k in places)


def rotation(reading: str = "roll", variant: str = "aligned-end") -> Primitive:
    """On-axis rotation, paper 3.2 steps (1)-(4): the mover turns one SEP pitch in place.

    The mover's SEP at the contact must change while the pivot's stays, so the two place arrays
    cannot face each other place to place both before and after; ``variant`` says when they do
    (docs/primitives.md section 0.2):

    ``aligned-end`` (chosen) they face place to place at the end, where the state [S-N-S-N; N-S-S-N]
        is the rotation-translation's step (1) [X-N-S-X; X-S-S-X] "connected between locations 2";
        at the start the mover's place 3 (N) sits on the pivot's place 2 (S), an N-S bond. Read with
        the facing arrays (roll), mover places 1..4 = SEPs 8, 7, 6, 5: mover SEP 7 replaces SEP 6 on
        pivot SEP 0, a turn of -30 deg (CW) with the centre fixed; expected contact (0, 7).
    ``aligned-start`` they face place to place at the start (mover places 7, 6, 5, 4), as in the
        second pass: the start has an off SEP at the contact and the end keeps the place-2 bond
        (mover SEP 6 N on pivot SEP 0 S), so no spin is commanded at all (section 0.1).

    Success (``trial.classify``): the centre stays (orbit within 7.5 deg) and, where the expected
    contact differs from the start pair, the start pair is released and the mover SEP one pitch
    away on either side touches pivot SEP 0 (either sense); otherwise (``aligned-start``)
    |turn| = 30 +- 15 deg.
    """
    _check_reading(reading, ("roll", "translate"))
    if variant not in ROTATION_VARIANTS:
        raise DonutsError(f"unknown rotation variant {variant!r}; choose one of {', '.join(ROTATION_VARIANTS)}")
    if variant == "aligned-start":
        return _from_sequence(
            "rotation",
            reading,
            ROTATION_SEQUENCE,
            (0.0, 30.0, (0, 6)),
            "on-axis rotation (arrays aligned at the start): the place-2 bond is kept",
            variant=variant,
        )
    shifted = rotation_mover_places(reading, variant)
    step = shifted[0] - shifted[1]  # +1 (roll: 8, 7, 6, 5) or -1 (translate: 4, 5, 6, 7)
    turn = -30.0 * step  # the SEP that reaches the pivot's place 2 is the mover's place 2
    return _from_sequence(
        "rotation",
        reading,
        ROTATION_SEQUENCE,
        (0.0, turn, (0, shifted[1])),
        "on-axis rotation (arrays aligned at the end): the mover turns one pitch "
        "in place, its place-2 SEP replacing place 3 on the pivot's place 2",
        mover_places=shifted,
        variant=variant,
    )


def rotation_translation(reading: str = "roll") -> Primitive:
    """Rotation-translation, paper 3.2 steps (1)-(3): contact moves from places 2 to places 3."""
    _check_reading(reading, ("roll", "translate"))
    m3 = MOVER_PLACES[reading][2]
    turn = 60.0 if reading == "roll" else 0.0
    return _from_sequence(
        "rotation-translation",
        reading,
        ROT_TRANS_SEQUENCE,
        (30.0, turn, (1, m3)),
        "rotation-translation: contact moves to the adjacent SEP on the pivot (place 3 on both)",
    )


def gear(reading: str = "roll", variant: str = "sequential", gap_s: float = 0.15) -> Primitive:
    """Gear-like move: travel 30 deg CCW about the pivot, as the planners assume (paper 4.1.2).

    Initial bond: pivot SEP 0 north, mover SEP 6 south. Target pair: pivot SEP 1 with the mover SEP
    the reading brings there (roll: 5, same-sep: 6, translate: 7).

    Variants (all ramped, one capacitor bank per module):

    ``sequential`` (11 charges, the paper's count): the pivot "prepares the next connection"
    (4.1.2): pivot SEP 1 north (5 charges); then the mover polarises its target SEP south
    (5 charges; same-sep: nothing, SEP 6 is already south); then the old bond is released: pivot
    SEP 0 off (1 charge). The mover is pulled to the next pair; only the pivot is pulsed at the end.
    ``sync`` (paper future work 2, synchronised switching in neighbouring modules): the same
    pulses, but the pivot's and the mover's target SEPs are charged at the same time, and the old
    bond is released on both modules at once (pivot SEP 0 and mover SEP 6 off; same-sep: pivot 0
    only). 11-12 charges.
    ``repel``: like sequential, but the old bond is turned into a repulsion ("the repulsion from
    the previous connection point will propel the module forward", 4.1.2): pivot SEP 0 is flipped
    south (5 charges) instead of switched off. 15 charges.
    ``sync-repel``: synchronised charging, then the old bond flipped to repel. 15 charges.
    """
    _check_reading(reading, READINGS)
    if variant not in GEAR_VARIANTS:
        raise DonutsError(f"unknown gear variant {variant!r}; choose one of {', '.join(GEAR_VARIANTS)}")
    target_m = {"roll": 5, "same-sep": 6, "translate": 7}[reading]
    turn = {"roll": 60.0, "same-sep": 30.0, "translate": 0.0}[reading]
    initial = {PIVOT: {0: 1.0}, MOVER: {6: -1.0}}
    t0 = 0.2
    flip = CHARGES_TO_FLIP * PULSE_S
    ev: list[PulseEvent] = []
    sync = variant.startswith("sync")
    ev.append(PulseEvent(t0, PIVOT, (1,), NORTH, CHARGES_TO_FLIP))
    t_mover = t0 if sync else t0 + flip + gap_s
    if target_m != 6:
        ev.append(PulseEvent(t_mover, MOVER, (target_m,), SOUTH, CHARGES_TO_FLIP))
        t_release = t_mover + flip + gap_s
    else:
        t_release = (t0 + flip + gap_s) if sync else t_mover
    if variant in ("repel", "sync-repel"):
        ev.append(PulseEvent(t_release, PIVOT, (0,), SOUTH, CHARGES_TO_FLIP))
    else:
        ev.append(PulseEvent(t_release, PIVOT, (0,), OFF, CHARGES_TO_OFF))
        if sync and target_m != 6:
            ev.append(PulseEvent(t_release, MOVER, (6,), OFF, CHARGES_TO_OFF))
    return Primitive(
        "gear",
        reading,
        variant,
        initial,
        tuple(ev),
        30.0,
        turn,
        (1, target_m),
        description=f"gear-like move, reading {reading}, {variant} switching",
    )


def build(name: str, reading: str | None = None, variant: str | None = None) -> Primitive:
    """The primitive called ``name`` (rotation | rotation-translation | gear)."""
    if name == "rotation":
        return rotation(reading or "roll", variant or "aligned-end")
    if name == "rotation-translation":
        if variant not in (None, "paper"):
            raise DonutsError(f"rotation-translation has no variant {variant!r} (only the paper's sequence)")
        return rotation_translation(reading or "roll")
    if name == "gear":
        return gear(reading or "roll", variant or "sequential")
    raise DonutsError(f"unknown primitive {name!r}; choose one of {', '.join(PRIMITIVES)}")


def readings_for(name: str) -> tuple[str, ...]:
    """The readings under which ``name`` can be expressed (see the module docstring)."""
    return READINGS if name == "gear" else ("roll", "translate")


def _check_reading(reading: str, allowed: tuple[str, ...]) -> None:
    if reading not in allowed:
        raise DonutsError(f"reading {reading!r} not available here; choose one of {', '.join(allowed)}")
