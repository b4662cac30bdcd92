"""Exact integration of the linear inverted pendulum with a piecewise-linear ZMP.

Per horizontal axis the LIPM is ``c̈ = ω² (c − z)`` with ω² = g / h. The planner's
control on each interval [t_k, t_k + τ] is the ZMP velocity ``u = ż`` (constant), so
the ZMP is piecewise linear and continuous, and ``e = c − z`` obeys ``ë = ω² e``:

    c(τ) = c0 ch + ċ0 sh / ω + z0 (1 − ch) + u (τ − sh / ω)
    ċ(τ) = c0 ω sh + ċ0 ch − z0 ω sh + u (1 − ch)
    z(τ) = z0 + u τ,                      c̈(τ) = ω² (c(τ) − z(τ))

with ch = cosh(ωτ), sh = sinh(ωτ). Because any linear functional f of e also obeys
f'' = ω² f, f cannot have an interior positive maximum: a bound ``f <= b`` (b >= 0)
that holds at both knots of an interval holds on the whole interval. The same holds
for the ZMP (linear in τ) inside a support box whose centre moves linearly. That is
why the constraints the QP imposes at the knots hold at every instant.
"""

from __future__ import annotations

import numpy as np

from robots import GRAVITY  # noqa: F401  (re-exported as planner.GRAVITY)


def transition(omega: float, tau: float) -> tuple[np.ndarray, np.ndarray]:
    """The state map over one interval: ``s(τ) = A s0 + B u`` with s = (c, ċ, z).

    Args:
        omega: LIPM natural frequency √(g/h). [1/s]
        tau: elapsed time in the interval. [s]

    Returns:
        A with shape (3, 3) and B with shape (3,).
    """
    ch = np.cosh(omega * tau)
    sh = np.sinh(omega * tau)
    a = np.array(
        [
            [ch, sh / omega, 1.0 - ch],
            [omega * sh, ch, -omega * sh],
            [0.0, 0.0, 1.0],
        ]
    )
    b = np.array([tau - sh / omega, 1.0 - ch, tau])
    return a, b


def condense(
    omega: float, dt: float, n: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The two LIPM modes at the knots as linear maps of the ZMP knots, computed stably.

    The forward-stable mode ζ = c − ċ/ω (ζ̇ = −ω (ζ − z)) is integrated forward from
    ζ_0; the unstable mode, the DCM ξ = c + ċ/ω (ξ̇ = ω (ξ − z)), is integrated
    backward from the rest condition ξ_N = z_N. Condensing the unstable system forward
    over a whole walk would multiply by e^(ωT) ≈ 1e16; this way every coefficient is at
    most 1 in magnitude. Then c = (ξ + ζ)/2 and ċ = ω (ξ − ζ)/2.

    With Z = (z_0, ..., z_n) the ZMP knots (linear in between):

        ζ_k = a^k ζ_0 + Mζ[k] @ Z,        ξ_k = Mξ[k] @ Z     (k = 0..n)

    Returns:
        (a^k for k = 0..n with shape (n + 1,), Mζ with shape (n + 1, n + 1),
        Mξ with shape (n + 1, n + 1)).
    """
    a = float(np.exp(-omega * dt))
    r = (1.0 - a) / (omega * dt)
    p = r - a  # weight of the interval's first ZMP knot (forward mode)
    q = 1.0 - r  # weight of its last knot
    powers = a ** np.arange(n + 1)
    m_zeta = np.zeros((n + 1, n + 1))
    m_xi = np.zeros((n + 1, n + 1))
    m_xi[n, n] = 1.0
    for k in range(1, n + 1):
        m_zeta[k] = a * m_zeta[k - 1]
        m_zeta[k, k - 1] += p
        m_zeta[k, k] += q
    for k in range(n - 1, -1, -1):
        m_xi[k] = a * m_xi[k + 1]
        m_xi[k, k] += q
        m_xi[k, k + 1] += p
    return powers, m_zeta, m_xi


def interpolate(
    omega: float, c0: np.ndarray, cd0: np.ndarray, z0: np.ndarray, u: np.ndarray, tau: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """CoM position, velocity, acceleration and ZMP at τ into an interval (any shape)."""
    ch = np.cosh(omega * tau)
    sh = np.sinh(omega * tau)
    e0 = c0 - z0
    ed0 = cd0 - u
    e = e0 * ch + ed0 * sh / omega
    ed = e0 * omega * sh + ed0 * ch
    z = z0 + u * tau
    return z + e, u + ed, omega * omega * e, z
