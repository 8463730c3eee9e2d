"""The outcome of a move, one definition for trials and the executor.

A move ends in one class (:data:`OUTCOMES`), judged at rest against the kinematic expectation
(``planners.world``: the mover centre at 2R from the pivot, 30 deg further round), in the world
frame about the pivot's actual centre:

* ``detached``: the centres are more than :data:`DETACH_R` apart (no magnet bond holds);
* ``success``: the connector state of the kinematic model: the mover touches the pivot with the
  expected SEP pair and no longer with the start pair :data:`START_CONTACT`, and rests nearer the
  target site than any other (orbit within :data:`ARRIVAL_TOL_DEG`, half a pitch). For on-axis
  rotation the centre stays (orbit within :data:`ORBIT_TOL_DEG`) and the mover's next SEP takes
  over the contact (variant ``aligned-end``; ``aligned-start``: a turn of 30 +- 15 deg);
* ``spun``: spun in place: orbit within :data:`ORBIT_TOL_DEG` of 0, turned by more than
  :data:`TURN_TOL_DEG`;
* ``slid``: still attached, but away from both the start and the target site;
* ``other``: no motion (orbit and turn small).

A trial whose simulation failed is not an outcome: it is an error (``donuts_mj.primitives.trial``).
The executor calls a move "achieved" when :func:`classify` says ``success``: the same test.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from donuts_mj.primitives.schedules import Primitive

OUTCOMES = ("success", "spun", "slid", "detached", "other")
ORBIT_TOL_DEG = 7.5  # deg: "at the start" (and the rigid-disc window of ``outcome_strict``)
ARRIVAL_TOL_DEG = 15.0  # deg, half a pitch: nearer the target site than the start (with the connector test)
START_CONTACT = (0, 6)  # (pivot SEP, mover SEP) touching at the start of every primitive scene
TURN_TOL_DEG = 15.0  # deg
DETACH_R = 2.25  # R: centres farther apart than this are detached (a 5.75 mm gap: no bond holds)


def classify(
    prim: Primitive,
    orbit_deg: float,
    turn_deg: float,
    dist_R: float,
    error: bool = False,
    contacts: Sequence[Sequence[int]] | None = None,
) -> str:
    """The outcome class (tolerances: the module docstring).

    ``contacts``: the touching (pivot SEP, mover SEP) pairs at the end. The on-axis rotation
    succeeds when the centre stays (orbit within the quarter pitch) and, given ``contacts`` and an
    expected pair other than the start pair (variant ``aligned-end``), the start pair is released
    and the mover SEP one pitch away on either side touches the pivot's SEP (either sense, as the
    turn window; the reading's sense is ``expected_contact``, the found one is in ``contacts``);
    for ``aligned-start`` (expected = start pair) |turn| = 30 +- 15 deg.
    Given ``contacts``, a move succeeds when the mover is attached, rests nearer the target site than any
    other (orbit within half a pitch of it) and touches the pivot with the expected SEP pair and no
    longer with the start pair (0, 6): the connector state of the kinematic model. Which mover SEP
    faces the pivot fixes the orientation, so no separate turn window applies (bonded flexible
    rings rest with turns of 44-50 deg for the roll's rigid-disc 60). Without ``contacts`` the
    rigid-disc window (orbit within +-7.5 deg of the target) is used instead (``strict``; reported
    beside it).
    """
    if error or not all(map(math.isfinite, (orbit_deg, turn_deg, dist_R))):
        return "other"
    if dist_R > DETACH_R:
        return "detached"
    at_start = abs(orbit_deg) <= ORBIT_TOL_DEG
    turn_ok = abs(turn_deg - prim.expected_turn_deg) <= TURN_TOL_DEG
    if prim.name == "rotation":
        if contacts is not None and tuple(prim.expected_contact) != START_CONTACT:
            # the connector state: the centre stays, the start pair is released and the mover's
            # next SEP on either side holds the pivot's SEP (one pitch in either sense, as the
            # turn window; the sense is reported)
            pairs = {tuple(int(v) for v in c) for c in contacts}
            p0, m0 = START_CONTACT
            spun_pairs = {(p0, (m0 + 1) % 12), (p0, (m0 - 1) % 12)}
            if at_start and pairs & spun_pairs and START_CONTACT not in pairs:
                return "success"
        elif at_start and abs(abs(turn_deg) - abs(prim.expected_turn_deg)) <= TURN_TOL_DEG:
            return "success"
    elif contacts is None:
        if abs(orbit_deg - prim.expected_orbit_deg) <= ORBIT_TOL_DEG and turn_ok:
            return "success"
    else:
        pairs = {tuple(int(v) for v in c) for c in contacts}
        if (
            abs(orbit_deg - prim.expected_orbit_deg) <= ARRIVAL_TOL_DEG
            and tuple(prim.expected_contact) in pairs
            and START_CONTACT not in pairs
        ):
            return "success"
    if at_start:
        return "spun" if abs(turn_deg) > TURN_TOL_DEG else "other"
    return "slid"
