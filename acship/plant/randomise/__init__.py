"""Domain randomisation: per-ship draws of CyberShip II's parameters, and the plant that steps them.

A run with ``[randomise] kind = "uniform"`` gives every ship of every episode its own ship: the true
plant's inertia, added mass, damping and actuator lags are drawn per ship and per episode from the
ranges of ``[randomise.params]``.  The controller, the observer's model and every reported nominal
quantity stay those of ``[plant]``: what a randomised ship changes is the world the controller meets,
as a real ship differs from its identified model.  ``kind = "none"`` (the default) builds no
randomised plant at all: the run is the nominal one, operation for operation.

The model (eq. 1 with D1-D3; M split as Fossen 2021, Sec. 6.3 writes it, M = M_RB + M_A)::

    M_A   = inertia_scale diag(-X_udot, -Y_vdot, -N_rdot) = inertia_scale diag(2, 10, 1)
            (Skjetne et al. 2004, Table 1; Y_rdot = N_vdot = 0)
    M_RB  = M - M_A = [[m, 0, 0], [0, m, m x_g], [0, m x_g, I_z]]
    M_i   = M_RB(m s_m,i, m x_g s_m,i, I_z s_I,i) + s_a,i M_A                      (per ship i)
    D_i   : row j of D3's table (d11, d22, d23, d32, d33) times s_d,ij (every coefficient of that entry)
    T_i   : the ``limits`` actuator's lag time constant per axis times s_T,ij

so that a factor of 1 is the nominal ship, a mass factor moves the hull's mass with its centre of
gravity (m x_g scales with m), and M_i keeps CyberShip II's structure (symmetric, m12 = m13 = 0, D1,
D2).  M_i is affine in (s_m, s_I, s_a), and the positive definite matrices are a convex cone, so M_i
is positive definite for every draw once it is at the eight corners of the ranges (checked at load).

Draws (``acship.seeding``): ship b of a batch run with seed s in episode e takes 11 uniforms on
[0, 1) from the stream ``("randomise", e, b)`` of s, in the fixed order of :data:`DRAW_COLUMNS`, and a
factor is lo + (hi - lo) u; a column is drawn whether its range is a point or not, so a change to one
range leaves every other factor as it was.  Ship b of a batch therefore equals ship b run alone, and
episode e + 1 draws new ships.  The Gymnasium batch gives ship i with seed s_i in its episode n the
draws of a one-ship run with seed s_i in episode n (its disturbance rule, docs/RL.md).
"""

from .draws import (
    ADDED_MASS,
    DRAW_COLUMNS,
    RANDOMISERS,
    RANGES,
    STREAM,
    NoRandomisation,
    Randomiser,
    ShipFactors,
    UniformParams,
    UniformRandomisation,
    build_randomiser,
    draw_uniforms,
    randomised,
    shifted_config,
    ship_inertia,
    split_inertia,
    unrandomised_config,
)
from .plant import PerShipParams, RandomisedCyberShip2, randomised_plant

__all__ = ["ADDED_MASS", "DRAW_COLUMNS", "RANDOMISERS", "RANGES", "STREAM", "NoRandomisation", "PerShipParams",
           "RandomisedCyberShip2", "Randomiser", "ShipFactors", "UniformParams", "UniformRandomisation",
           "build_randomiser", "draw_uniforms", "randomised", "randomised_plant", "shifted_config", "ship_inertia",
           "split_inertia", "unrandomised_config"]
