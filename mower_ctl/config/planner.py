"""Planner parameter sets (docs/planner.md). Pure data; the planner reads it."""

from __future__ import annotations

from dataclasses import dataclass, replace

from mower_base.params import param

# improved-plus's navigation grid: blocked within this beyond an obstacle's (inflated) radius
# and within this inside the planner's lane (m); its paths keep to the free cells when the
# grid has a way through
PLUS_HARD_CLEARANCE_M = 0.2
PLUS_ROW_HARD_M = 0.2


@dataclass(frozen=True, slots=True)
class ApfParams:
    """Gains and geometry of the potential fields. Every ambiguous choice of the paper is here."""

    k_att: float = param(15.0, ge=0.01, le=1000, doc="attraction gain k, eq. (1)-(2)")
    eta_rep: float = param(30.0, ge=0, le=1000, doc="repulsion gain eta, eq. (3)-(6)")
    eta_edge: float = param(40.0, ge=0, le=1000, doc="tree-row boundary gain eta_edge, eq. (7)")
    rho0_m: float = param(3.0, ge=0.05, le=20, doc="obstacle influence semi-axis along the row")
    rho1_m: float | None = param(
        None, ge=0.05, le=20, doc="semi-axis across the row; None = rho0/2"
    )
    step_m: float = param(0.1, ge=0.01, le=1.0, doc="planning step l, eq. (14)-(15)")
    robot_radius_m: float = param(0.5, ge=0.01, le=5, doc="R of the goal-distance factor, eq. (4)")
    d_star_factor: float = param(2.0, ge=0.01, le=100, doc="choice: d* = factor * rho0, eq. (1)")
    edge_v: float | None = param(None, ge=0.001, le=1000, doc="choice: v of eq. (7); None = L^2/48")
    goal_tolerance_m: float = param(
        0.1, ge=0.001, le=2, doc="choice: goal reached within this distance"
    )
    traditional_exponent: float = param(
        1.0, ge=0, le=10, doc="exponent m of traditional-m1's rho_g^m factor"
    )
    max_length_factor: float = param(
        3.0, ge=1, le=10, doc="give up after this many straight lengths"
    )
    stall_window_steps: int = param(60, ge=5, le=10_000, doc="local-minimum test window (steps)")
    stall_min_progress: float = param(
        0.1, gt=0, lt=1, doc="a stall: goal distance improved < this fraction of the window travel"
    )
    plus_margin_m: float = param(
        0.2,
        ge=0,
        le=2,
        doc="improved-plus: the travel cost rises within this beyond the hard clearance "
        "(0.2 m past the radius). 0.1-0.25 all solve the benchmark; 0.25 makes paper sim 2 "
        "20.25 m, just over the paper's 20.24",
    )
    plus_row_margin_m: float = param(
        0.3, ge=0, le=2, doc="improved-plus: wanted distance inside rows"
    )
    plus_min_turn_radius_m: float = param(
        1.2, ge=0.01, le=20, doc="improved-plus: smallest turning radius of the rollout"
    )
    plus_grid_m: float = param(0.05, ge=0.01, le=0.25, doc="improved-plus: navigation grid cell")

    def __post_init__(self) -> None:
        if self.rho1_m is not None and self.rho1_m > self.rho0_m:
            raise ValueError("rho1_m must be <= rho0_m (the ellipse is long along the row)")

    @property
    def rho1(self) -> float:
        return self.rho0_m / 2.0 if self.rho1_m is None else self.rho1_m

    @property
    def d_star_m(self) -> float:
        return self.d_star_factor * self.rho0_m

    def with_(self, **changes: float) -> ApfParams:
        return replace(self, **changes)


# The paper's two sets (sec. 3.2.1 and 3.2.2); config/planner.yaml states the same numbers.
PAPER_SIM = ApfParams(k_att=15.0, eta_rep=20.0, eta_edge=35.0, rho0_m=2.0, step_m=0.05)
PAPER_FIELD = ApfParams(k_att=15.0, eta_rep=30.0, eta_edge=40.0, rho0_m=3.0, step_m=0.1)
PAPER_SETS = {"paper_sim": PAPER_SIM, "paper_field": PAPER_FIELD}
MAX_PLANNER_SETS = 64  # named sets in one file
