"""How the executor runs moves and handles failures (MuJoCo-free, so the CLI can show the defaults)."""

from __future__ import annotations

from dataclasses import dataclass

#: Dynamic neighbourhood of a move: modules within this many contacts of the mover are simulated
#: (the pivot and its neighbours at 2), the smallest that matched full dynamics in
#: ``experiments.neighbourhood_check`` (docs/executor.md); None simulates the whole collective.
DEFAULT_HOPS = 2
#: Centre distance (R) within which a module can touch or magnetically reach a dynamic module
#: during one 30-degree move: the mover sweeps within 2R of its start, a ring reaches 2R, the SEP
#: cutoff (40 mm) is 1.7 R: 2 + 2 + 1.7 rounded up.
DEFAULT_STATIC_REACH_R = 6.0
#: The profile the executor uses unless told otherwise.
DEFAULT_PROFILE = "gear-tuned"


@dataclass
class ExecutorSettings:
    """How moves are run and how failures are handled (all recorded in execution.json)."""

    hops: int | None = DEFAULT_HOPS  # dynamic neighbourhood: contacts around the mover; None = full
    static_reach_R: float = DEFAULT_STATIC_REACH_R
    max_retries: int = 2  # retries of the same move when the mover stays at its start
    max_replans: int = 50  # closed-loop re-plans before giving up
    max_moves: int | None = None  # cap on move records (default: 3 x planned + 50)
    lead_s: float = 0.1  # s before the primitive's first pulse (after release/bond pulses)
    settle_min_s: float = 0.15  # s after the last pulse before the early stop may end the move
    rest_speed_m_per_s: float = 0.002  # mover centre speed below which it counts as resting
    rest_spin_rad_per_s: float = 0.05
    early_stop: bool = True
    bond_new_contacts: bool = True  # bond the mover's new contacts (N-S) after an achieved move
    # open loop: after a failed move (retries spent) put the mover where the plan says and go on with
    # the plan, instead of re-synchronising from the physical state and re-planning; every move of
    # the plan is then attempted once from its planned start (per-move physics along a whole plan)
    open_loop: bool = False
    # closed loop: a move that failed (retries spent) is refused to the re-planner in the state it
    # failed from (Collective.forbidden), as a controller remembers what it tried; False: re-plan
    # blind, which with a deterministic planner repeats the same failing move
    avoid_failed: bool = True
    # closed loop: a kinematic state that achieved moves led to more than this many times is a
    # live-lock (the plans cycle through it); the move planned from it is then refused there
    max_state_visits: int = 3
    # closed loop: after a failed move, first look for at most this many moves of the mover alone
    # that bring it to where the failed move should have put it (planners.repair.mover_path), and
    # go on with the plan; a full re-plan only when there is none (or after ``max_repairs_in_a_row``
    # repairs with no achieved move between them). 0: always re-plan (the behaviour before)
    repair_moves: int = 0
    max_repairs_in_a_row: int = 2
    # moves whose first attempts run at the same time on worker threads (the next ones from the
    # state they find if the moves before them are achieved as planned; a result is used only when
    # it started from exactly the state in line execution reaches, so the execution is the same
    # as with 1). None: 3 when the C SEP plugin runs and two cores are available, else 1
    lookahead: int | None = None

    def __post_init__(self) -> None:
        from donuts_core.errors import DonutsError

        for name in ("max_retries", "max_replans", "repair_moves", "max_repairs_in_a_row"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise DonutsError(f"{name} must be an integer >= 0, got {value!r}")
        if self.max_moves is not None and (
            isinstance(self.max_moves, bool) or not isinstance(self.max_moves, int) or self.max_moves < 1
        ):
            raise DonutsError(f"max_moves must be an integer >= 1 or None, got {self.max_moves!r}")
        if self.hops is not None and (isinstance(self.hops, bool) or not isinstance(self.hops, int) or self.hops < 0):
            raise DonutsError(f"hops must be an integer >= 0 or None (full), got {self.hops!r}")
        if self.lookahead is not None and (
            isinstance(self.lookahead, bool) or not isinstance(self.lookahead, int) or self.lookahead < 1
        ):
            raise DonutsError(f"lookahead must be an integer >= 1 or None (auto), got {self.lookahead!r}")

    def to_json(self) -> dict:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}
