"""The contact schedule of a `Gait`: phases, footholds and which foot stands when."""

from __future__ import annotations

import dataclasses

from robots import Side

from ._settings import Gait


@dataclasses.dataclass(frozen=True, kw_only=True)
class Phase:
    """One contact phase, on whole knots [k_start, k_end).

    The ZMP support box is centred at ``(1 − λ) F[a] + λ F[b]`` where F are the
    footholds; λ goes linearly from ``lam_start`` at ``k_start`` to ``lam_end`` at
    ``k_ramp_end`` and stays there until ``k_end``. In single support a = b = the
    stance foothold. ``swing`` is the foothold index that lands at the end of a
    single-support phase (None in double support).
    """

    k_start: int
    k_end: int
    a: int
    b: int
    lam_start: float
    lam_end: float
    k_ramp_end: int
    swing: int | None

    def lam(self, k: int) -> float:
        if self.k_ramp_end == self.k_start:
            return self.lam_end
        s = min(1.0, (k - self.k_start) / (self.k_ramp_end - self.k_start))
        return (1.0 - s) * self.lam_start + s * self.lam_end


@dataclasses.dataclass(frozen=True, kw_only=True)
class Schedule:
    """Footholds F[0..M+1] and phases of a walk with M steps.

    F[0] is the initial foot of ``gait.first_swing``, F[1] the other initial foot,
    F[1 + j] the landing of step j (j = 1..M), the QP's footstep variables. Step j
    stands on F[j] and swings the foot that lands at F[j + 1].
    """

    steps: int
    sides: tuple[Side, ...]  # side of each foothold, length M + 2
    phases: tuple[Phase, ...]
    lift_knot: tuple[int, ...]  # per step j = 1..M (index j - 1)
    land_knot: tuple[int, ...]

    @property
    def footholds(self) -> int:
        return self.steps + 2

    def contact_knots(self, n: int) -> list[tuple[int, int]]:
        """Contact interval (first knot, last knot) of each foothold; n = last knot."""
        out = []
        for i in range(self.footholds):
            start = 0 if i < 2 else self.land_knot[i - 2]
            # Foothold i is lifted by step i + 1 (it is the foot that swings then).
            j_lift = i + 1
            end = self.lift_knot[j_lift - 1] if j_lift <= self.steps else n
            out.append((start, end))
        return out


def build_schedule(gait: Gait) -> Schedule:
    dt = gait.dt
    n = gait.knots
    k_ss = round(gait.step_duration / dt)
    k_ds = round(gait.double_support / dt)
    k_ids = round(gait.initial_double_support / dt)
    k_fds = round(gait.final_double_support / dt)
    # Largest M with k_ids + M k_ss + (M - 1) k_ds + k_fds <= n.
    steps = (n - k_ids - k_fds + k_ds) // (k_ss + k_ds)
    other = gait.first_swing.other
    sides = [gait.first_swing, other]
    for j in range(1, steps + 1):
        sides.append(gait.first_swing if j % 2 == 1 else other)
    phases = [
        # Both initial feet are fixed: the ZMP may use their whole convex hull (the QP adds
        # its facets), the reference is their midpoint.
        Phase(
            k_start=0, k_end=k_ids, a=0, b=1, lam_start=0.5, lam_end=0.5, k_ramp_end=0, swing=None
        )
    ]
    lift, land = [], []
    k = k_ids
    for j in range(1, steps + 1):
        phases.append(
            Phase(
                k_start=k,
                k_end=k + k_ss,
                a=j,
                b=j,
                lam_start=0.0,
                lam_end=0.0,
                k_ramp_end=k,
                swing=j + 1,
            )
        )
        lift.append(k)
        k += k_ss
        land.append(k)
        if j < steps:
            phases.append(
                Phase(
                    k_start=k,
                    k_end=k + k_ds,
                    a=j,
                    b=j + 1,
                    lam_start=0.0,
                    lam_end=1.0,
                    k_ramp_end=k + k_ds,
                    swing=None,
                )
            )
            k += k_ds
    # Final double support: shift the ZMP box to between the two last footholds, stay.
    phases.append(
        Phase(
            k_start=k,
            k_end=n,
            a=steps,
            b=steps + 1,
            lam_start=0.0,
            lam_end=0.5,
            k_ramp_end=min(n, k + k_ds),
            swing=None,
        )
    )
    return Schedule(
        steps=steps,
        sides=tuple(sides),
        phases=tuple(phases),
        lift_knot=tuple(lift),
        land_knot=tuple(land),
    )
