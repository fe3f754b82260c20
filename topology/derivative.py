"""Topological derivative of the poroelastic total potential energy.

Pure numpy, vectorised over cells (or quadrature points): every function takes
the in-plane strain as an array of shape ``(..., 3)`` holding
``(e_xx, e_yy, e_xy)`` with the *tensor* shear component
(``e_xy = ½(∂u_x/∂y + ∂u_y/∂x)``, not the engineering shear ``2 e_xy``), and
material parameters that are scalars or arrays broadcastable to
``strain.shape[:-1]``.

The formulas are those of the seed paper (Luz Filho & Novotny, WCCM 2020,
eqs. (37)-(41)) in the form checked in ``/work/shared/reference/physics.md``
§1.3 (Eshelby derivation and P2 FEM energy differences):

* the first term uses the *effective* stress ``C e`` of the *undamaged*
  material, not the total stress ``C e - α p I``;
* the factor written "ρ" in the p² term of the seed is 1 at every undamaged
  point, where nucleation is evaluated;
* plane strain: ``a = (λ+μ)/μ = 1/(1-2ν)``, ``b = (λ+3μ)/(λ+μ) = 3-4ν``.

The nucleation criterion of the Francfort-Marigo/Griffith functional
``F = J + κ|ω|`` is ``D_T J(x) + κ < 0`` at a point outside the damaged set;
:func:`quadratic_in_load` locates the load factor where it is first met, and
:func:`kappa_from_fracture_energy` converts a fracture energy ``G_c`` into
``κ_δ``.

Units: stresses, pressures and Lamé parameters in Pa; strains dimensionless;
topological derivatives and κ in J/m³ (= Pa), i.e. energy change per unit
inclusion area per unit thickness.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "fit_quadratic",
    "kappa_from_fracture_energy",
    "polarization_coefficients",
    "quadratic_coefficients_from_states",
    "quadratic_in_load",
    "topological_derivative_energy",
    "topological_derivative_prestress",
]


def _plane_strain_ab(lam: ArrayLike, mu: ArrayLike) -> tuple[NDArray, NDArray]:
    """Return the plane-strain constants ``a = (λ+μ)/μ`` and ``b = (λ+3μ)/(λ+μ)``."""
    lam = np.asarray(lam, dtype=float)
    mu = np.asarray(mu, dtype=float)
    if np.any(mu <= 0.0) or np.any(lam + mu <= 0.0):
        raise ValueError("need mu > 0 and lam + mu > 0 (plane-strain bulk modulus > 0)")
    return (lam + mu) / mu, (lam + 3.0 * mu) / (lam + mu)


def _split_strain(strain: ArrayLike) -> tuple[NDArray, NDArray, NDArray]:
    e = np.asarray(strain, dtype=float)
    if e.ndim == 0 or e.shape[-1] != 3:
        raise ValueError(f"strain must have shape (..., 3) = (e_xx, e_yy, e_xy); got {e.shape}")
    return e[..., 0], e[..., 1], e[..., 2]


def polarization_coefficients(
    lam: ArrayLike, mu: ArrayLike, gamma: ArrayLike
) -> tuple[NDArray, NDArray]:
    """Coefficients of the plane-strain polarization tensor of a circular inclusion.

    Seed eqs. (40)-(41)::

        P_γ = c_I 𝕀 + c_II I⊗I,
        c_I  = -½ (1-γ)/(1+bγ) (1+b),
        c_II = -¼ (1-γ)²/((1+bγ)(1+aγ)) (a-b),

    with ``a = (λ+μ)/μ`` and ``b = (λ+3μ)/(λ+μ)``. ``𝕀`` is the fourth-order
    identity (``𝕀 σ·e = σ:e``) and ``(I⊗I) σ·e = tr σ tr e``.

    Parameters
    ----------
    lam, mu : array_like
        Lamé parameters of the undamaged matrix, Pa (only their ratio enters).
    gamma : array_like
        Stiffness contrast γ = (inclusion stiffness)/(matrix stiffness), ≥ 0,
        dimensionless (γ = ρ0 ≪ 1 for damage).

    Returns
    -------
    c_I, c_II : ndarray
        Dimensionless coefficients, broadcast over the inputs.

    Examples
    --------
    A hole (γ = 0) for ν = 0 (λ = 0, so a = 1, b = 3):

    >>> c1, c2 = polarization_coefficients(0.0, 1.0, 0.0)
    >>> float(c1), float(c2)
    (-2.0, 0.5)

    For ν = 1/4 (λ = μ) a = b = 2 and the I⊗I part vanishes.
    """
    a, b = _plane_strain_ab(lam, mu)
    g = np.asarray(gamma, dtype=float)
    c_i = -0.5 * (1.0 - g) / (1.0 + b * g) * (1.0 + b)
    c_ii = -0.25 * (1.0 - g) ** 2 * (a - b) / ((1.0 + b * g) * (1.0 + a * g))
    return c_i, c_ii


def _polarization_energy(e_xx, e_yy, e_xy, lam, mu, gamma) -> NDArray:
    """``P_γ C e·e`` with ``C e = λ tr e I + 2μ e`` (undamaged effective stress)."""
    lam = np.asarray(lam, dtype=float)
    mu = np.asarray(mu, dtype=float)
    c_i, c_ii = polarization_coefficients(lam, mu, gamma)
    tr = e_xx + e_yy
    ee = e_xx**2 + e_yy**2 + 2.0 * e_xy**2  # e:e
    sig_e = lam * tr**2 + 2.0 * mu * ee  # σ:e
    trsig_tre = 2.0 * (lam + mu) * tr**2  # tr σ tr e (2D)
    return c_i * sig_e + c_ii * trsig_tre


def topological_derivative_energy(
    strain: ArrayLike,
    pressure: ArrayLike,
    *,
    lam: ArrayLike,
    mu: ArrayLike,
    alpha: ArrayLike,
    gamma: ArrayLike,
    gamma_alpha: ArrayLike,
) -> NDArray:
    """Topological derivative D_T J of the poroelastic total potential energy.

    Checked form of physics.md §1.3 (seed eq. (39) with ρ = 1)::

        D_T J = P_γ C e·e + (1-γ_α)(1+a)/(1+aγ) α p tr e
                - (1-γ_α)² α² p² / (2 μ (1+aγ)),

    for J = ½∫C_γ e·e - ∫α_γ p div u - (boundary work) at frozen pressure,
    perturbed by a small circular inclusion with stiffness γC and Biot
    coefficient γ_α α. ``C e = λ tr e I + 2μ e`` is the effective stress of
    the *undamaged* material. Then
    ``J(ω ∪ B_ε(x)) = J(ω) + π ε² D_T J(x) + o(ε²)``.

    Parameters
    ----------
    strain : array_like, shape (..., 3)
        Unperturbed in-plane strain ``(e_xx, e_yy, e_xy)``, tensor shear,
        dimensionless.
    pressure : array_like
        Pore pressure p, Pa, broadcastable to ``strain.shape[:-1]``.
    lam, mu : array_like
        Lamé parameters of the undamaged matrix (plane strain), Pa.
    alpha : array_like
        Biot-Willis coefficient of the matrix, dimensionless.
    gamma : array_like
        Stiffness contrast of the inclusion, dimensionless.
    gamma_alpha : array_like
        Biot-coefficient contrast α^f/α, dimensionless.

    Returns
    -------
    ndarray
        D_T J per cell, J/m³ (Pa). Negative values mean that nucleating the
        inclusion lowers the potential energy.

    Examples
    --------
    Row 1 of the table in physics.md §1.3 (E = 1, ν = 1/4, α = 0.8):

    >>> e0 = [1e-3, -4e-4, 3e-4]
    >>> d = topological_derivative_energy(e0, 0.0, lam=0.4, mu=0.4, alpha=0.8,
    ...                                   gamma=1e-3, gamma_alpha=1.0)
    >>> print(f"{float(d):.5e}")
    -1.81854e-06
    """
    e_xx, e_yy, e_xy = _split_strain(strain)
    a, _ = _plane_strain_ab(lam, mu)
    mu = np.asarray(mu, dtype=float)
    g = np.asarray(gamma, dtype=float)
    ap = np.asarray(alpha, dtype=float) * np.asarray(pressure, dtype=float)
    d_alpha = 1.0 - np.asarray(gamma_alpha, dtype=float)
    tr = e_xx + e_yy
    return (
        _polarization_energy(e_xx, e_yy, e_xy, lam, mu, g)
        + d_alpha * (1.0 + a) / (1.0 + a * g) * ap * tr
        - d_alpha**2 * ap**2 / (2.0 * mu * (1.0 + a * g))
    )


def topological_derivative_prestress(
    strain: ArrayLike,
    *,
    lam: ArrayLike,
    mu: ArrayLike,
    gamma: ArrayLike,
    s0: ArrayLike,
    zeta: ArrayLike,
) -> NDArray:
    """Topological derivative with an initial (in-situ) stress, physics.md §1.3b.

    Matrix stress ``σ = C e + s0``, inclusion stress ``σ = γ C e + ζ s0``,
    energy ``Π = ½∫C_γ e·e + ∫s_γ·e - work``. With the 2D split
    ``s0 = s_m I + s_dev`` (``s_m = ½ tr s0``)::

        D_T J = P_γ C e·e
                + (ζ-1) [ (1+a)/(1+aγ) s_m tr e + (1+b)/(1+bγ) s_dev·e ]
                - (ζ-1)² [ s_m²/(2μ(1+aγ)) + b |s_dev|²/(4μ(1+bγ)) ].

    The pore-pressure case of :func:`topological_derivative_energy` is
    ``s0 = -α p I``, ``ζ = γ_α``. ζ = γ degrades the prestress with the
    stiffness; ζ = 1 leaves it unchanged in the inclusion (then only the
    polarization term remains).

    Parameters
    ----------
    strain : array_like, shape (..., 3)
        Unperturbed in-plane strain ``(e_xx, e_yy, e_xy)``, tensor shear,
        dimensionless.
    lam, mu : array_like
        Lamé parameters of the undamaged matrix (plane strain), Pa.
    gamma : array_like
        Stiffness contrast of the inclusion, dimensionless.
    s0 : array_like, shape (..., 3)
        Initial stress ``(s_xx, s_yy, s_xy)`` of the matrix, Pa (tension
        positive), broadcastable against ``strain``.
    zeta : array_like
        Prestress contrast ζ in the inclusion, dimensionless.

    Returns
    -------
    ndarray
        D_T J per cell, J/m³ (Pa).

    Examples
    --------
    A pressure written as an initial stress -αpI gives the same value as
    :func:`topological_derivative_energy` (row 3 of physics.md §1.3):

    >>> e0 = [1e-3, -4e-4, 3e-4]
    >>> s0 = [-0.8e-3, -0.8e-3, 0.0]
    >>> d = topological_derivative_prestress(e0, lam=0.4, mu=0.4, gamma=1e-3,
    ...                                      s0=s0, zeta=1.25)
    >>> print(f"{float(d):.5e}")
    -2.22772e-06
    """
    e_xx, e_yy, e_xy = _split_strain(strain)
    s = np.asarray(s0, dtype=float)
    if s.ndim == 0 or s.shape[-1] != 3:
        raise ValueError(f"s0 must have shape (..., 3) = (s_xx, s_yy, s_xy); got {s.shape}")
    s_xx, s_yy, s_xy = s[..., 0], s[..., 1], s[..., 2]
    a, b = _plane_strain_ab(lam, mu)
    mu = np.asarray(mu, dtype=float)
    g = np.asarray(gamma, dtype=float)
    dz = np.asarray(zeta, dtype=float) - 1.0

    s_m = 0.5 * (s_xx + s_yy)
    d_xx = 0.5 * (s_xx - s_yy)  # s_dev = [[d_xx, s_xy], [s_xy, -d_xx]]
    tr = e_xx + e_yy
    sdev_e = d_xx * (e_xx - e_yy) + 2.0 * s_xy * e_xy
    sdev2 = 2.0 * d_xx**2 + 2.0 * s_xy**2
    return (
        _polarization_energy(e_xx, e_yy, e_xy, lam, mu, g)
        + dz * ((1.0 + a) / (1.0 + a * g) * s_m * tr + (1.0 + b) / (1.0 + b * g) * sdev_e)
        - dz**2 * (s_m**2 / (2.0 * mu * (1.0 + a * g)) + b * sdev2 / (4.0 * mu * (1.0 + b * g)))
    )


def fit_quadratic(
    loads: Sequence[float] | ArrayLike, values: Sequence[ArrayLike] | ArrayLike
) -> tuple[NDArray, NDArray, NDArray]:
    """Coefficients of ``D(λ) = A + Bλ + Cλ²`` from values at three load factors.

    Because the displacement is affine in a load factor λ (in-situ part fixed,
    pressure/injection part scaled), D_T J is exactly quadratic in λ
    (physics.md §1.3). Three evaluations at distinct λ determine it per cell;
    the fit is exact interpolation, not least squares.

    Parameters
    ----------
    loads : sequence of 3 floats
        Distinct load factors λ_0, λ_1, λ_2 (dimensionless, or in the unit of
        the scaled load, e.g. Pa for a well pressure).
    values : sequence of 3 array_like
        D_T J at those load factors, J/m³; each entry of shape ``(...)``
        (same shape for all three).

    Returns
    -------
    A, B, C : ndarray
        Per-cell coefficients, J/m³, J/m³ per load unit, J/m³ per load unit².

    Examples
    --------
    >>> a, b, c = fit_quadratic([0.0, 1.0, 2.0], [[1.0], [0.0], [-3.0]])
    >>> float(a[0]), float(b[0]), float(c[0])
    (1.0, 0.0, -1.0)
    """
    lam = np.asarray(loads, dtype=float)
    if lam.shape != (3,):
        raise ValueError(f"need exactly three load factors; got shape {lam.shape}")
    if np.min(np.abs(lam[:, None] - lam[None, :]) + np.eye(3)) == 0.0:
        raise ValueError(f"load factors must be distinct; got {lam}")
    v = np.stack([np.asarray(x, dtype=float) for x in values])
    if v.shape[0] != 3:
        raise ValueError(f"need exactly three value arrays; got {v.shape[0]}")
    l0, l1, l2 = lam
    v0, v1, v2 = v
    # Newton divided differences: stable and exact for a quadratic.
    d01 = (v1 - v0) / (l1 - l0)
    d12 = (v2 - v1) / (l2 - l1)
    c = (d12 - d01) / (l2 - l0)
    b = d01 - c * (l0 + l1)
    a = v0 - b * l0 - c * l0**2
    return a, b, c


def quadratic_coefficients_from_states(
    strain_0: ArrayLike,
    pressure_0: ArrayLike,
    strain_1: ArrayLike,
    pressure_1: ArrayLike,
    *,
    lam: ArrayLike,
    mu: ArrayLike,
    alpha: ArrayLike,
    gamma: ArrayLike,
    gamma_alpha: ArrayLike,
    loads: tuple[float, float] = (0.0, 1.0),
) -> tuple[NDArray, NDArray, NDArray]:
    """Exact ``A, B, C`` of D_T J(λ) from two mechanical states.

    For a linear mechanics problem the state is affine in the load factor:
    ``e(λ) = e_0 + (λ-λ_0)/(λ_1-λ_0) (e_1 - e_0)``, likewise p. So two
    mechanics solves, at ``λ_0`` and ``λ_1``, determine D_T J(λ) for every λ;
    this evaluates :func:`topological_derivative_energy` at λ_0, λ_1 and
    2λ_1-λ_0 along that line and calls :func:`fit_quadratic`.

    Parameters
    ----------
    strain_0, strain_1 : array_like, shape (..., 3)
        Strains ``(e_xx, e_yy, e_xy)`` (tensor shear) at ``loads[0]`` and
        ``loads[1]``, dimensionless.
    pressure_0, pressure_1 : array_like
        Pore pressures at the two load factors, Pa.
    lam, mu, alpha, gamma, gamma_alpha : array_like
        As in :func:`topological_derivative_energy`.
    loads : (float, float)
        The two distinct load factors of the states.

    Returns
    -------
    A, B, C : ndarray
        Coefficients of ``D_T J(λ) = A + Bλ + Cλ²``, J/m³ per load unit^k.

    Examples
    --------
    Pure pressure loading from zero: D_T J scales with λ².

    >>> e1 = [1e-3, -4e-4, 3e-4]
    >>> a, b, c = quadratic_coefficients_from_states(
    ...     [0.0, 0.0, 0.0], 0.0, e1, 1e-3, lam=0.4, mu=0.4, alpha=0.8,
    ...     gamma=1e-3, gamma_alpha=1.25)
    >>> print(f"{float(a):.1e} {float(c):.5e}")
    0.0e+00 -2.22772e-06
    """
    l0, l1 = (float(x) for x in loads)
    if l0 == l1:
        raise ValueError("the two load factors must be distinct")
    e0 = np.asarray(strain_0, dtype=float)
    e1 = np.asarray(strain_1, dtype=float)
    p0 = np.asarray(pressure_0, dtype=float)
    p1 = np.asarray(pressure_1, dtype=float)
    material = {"lam": lam, "mu": mu, "alpha": alpha, "gamma": gamma, "gamma_alpha": gamma_alpha}
    values = [
        topological_derivative_energy(e0, p0, **material),
        topological_derivative_energy(e1, p1, **material),
        topological_derivative_energy(2.0 * e1 - e0, 2.0 * p1 - p0, **material),
    ]
    return fit_quadratic([l0, l1, 2.0 * l1 - l0], values)


def quadratic_in_load(
    kappa: ArrayLike,
    *,
    coefficients: tuple[ArrayLike, ArrayLike, ArrayLike] | None = None,
    loads: Sequence[float] | None = None,
    values: Sequence[ArrayLike] | None = None,
) -> NDArray:
    """Critical load factor per cell: smallest λ ≥ 0 with ``A + Bλ + Cλ² = -κ``.

    Nucleation at a point occurs when ``D_T J(λ) + κ ≤ 0`` (physics.md §1.3,
    §1.4). With D_T J exactly quadratic in the load factor, the onset load
    is a root of ``g(λ) = Cλ² + Bλ + (A+κ)``, found in closed form per cell
    (cancellation-free quadratic formula).

    Give either ``coefficients=(A, B, C)`` or ``loads`` and ``values``
    (D_T J at three distinct load factors, fitted by :func:`fit_quadratic`).

    Parameters
    ----------
    kappa : array_like
        Griffith dissipation density κ_δ, J/m³ (scalar or per cell).
    coefficients : (A, B, C), optional
        Per-cell coefficients of D_T J(λ), J/m³ per load unit^k.
    loads : sequence of 3 floats, optional
        Load factors at which ``values`` were evaluated.
    values : sequence of 3 array_like, optional
        D_T J at ``loads``, J/m³.

    Returns
    -------
    ndarray
        Critical load factor per cell, in the unit of ``loads``:

        * ``0.0`` where the criterion already holds at λ = 0 (``A + κ ≤ 0``);
        * the smallest positive root of ``g`` otherwise (a tangential touch
          counts as reached);
        * ``inf`` where no positive root exists.

    Examples
    --------
    D_T J(λ) = -λ² with κ = 4 is critical at λ = 2:

    >>> lc = quadratic_in_load(4.0, coefficients=([0.0, 0.0, -5.0], 0.0, [-1.0, 1.0, -1.0]))
    >>> lc.tolist()
    [2.0, inf, 0.0]
    """
    if coefficients is not None:
        if loads is not None or values is not None:
            raise ValueError("give either coefficients or loads and values, not both")
        a, b, c = (np.asarray(x, dtype=float) for x in coefficients)
    elif loads is not None and values is not None:
        a, b, c = fit_quadratic(loads, values)
    else:
        raise ValueError("give coefficients=(A, B, C) or both loads and values")

    a, b, c, k = np.broadcast_arrays(a, b, c, np.asarray(kappa, dtype=float))
    g0 = a + k  # g(0)
    disc = b * b - 4.0 * c * g0
    sq = np.sqrt(np.where(disc >= 0.0, disc, 0.0))
    q = -0.5 * (b + np.copysign(sq, b))  # q has the sign of -b: no cancellation
    with np.errstate(divide="ignore", invalid="ignore"):
        r1 = q / c  # root; ±inf/nan when c = 0 (linear case)
        r2 = g0 / q  # root; the linear root -g0/b when c = 0
    r1 = np.where(np.isfinite(r1) & (r1 > 0.0), r1, np.inf)
    r2 = np.where(np.isfinite(r2) & (r2 > 0.0), r2, np.inf)
    root = np.minimum(r1, r2)
    out = np.where(disc >= 0.0, root, np.inf)
    out = np.where(g0 <= 0.0, 0.0, out)
    return out if out.ndim else out[()]


def kappa_from_fracture_energy(G_c: ArrayLike, delta: ArrayLike, c: float = 2.0 / np.pi) -> NDArray:
    """Griffith dissipation density ``κ_δ = c G_c / δ`` of a damaged band.

    A crack represented by a damaged band of width δ that advances by dℓ
    dissipates ``κ δ dℓ``; Griffith energetics alone give c = 1
    (physics.md §1.5(a)). The default ``c = 2/π`` is the value that makes the
    criterion ``-D_T J ≥ κ_δ`` at r = δ/2 ahead of a sharp tip (the centre of
    the next ball) consistent with ``G = G_c`` straight ahead, from the
    near-tip asymptotics ``-D_T J = G f(θ)/(π r)`` (physics.md §1.5(b)(i)).
    Neither value accounts for tip blunting by the finite band or for FE
    resolution at r ~ h: the final calibration of c is done later,
    numerically, with the pressurised-crack (Sneddon/Griffith) test on the
    production mesh (physics.md §1.5(b)(iii)).

    Parameters
    ----------
    G_c : array_like
        Critical energy release rate (fracture energy), J/m².
    delta : array_like
        Width of the damaged band (≈ ball diameter / element size), m.
    c : float, optional
        Dimensionless calibration constant; default 2/π ≈ 0.6366.

    Returns
    -------
    ndarray
        κ_δ, J/m³.

    Examples
    --------
    >>> print(f"{float(kappa_from_fracture_energy(100.0, 0.025)):.2f}")
    2546.48
    >>> float(kappa_from_fracture_energy(100.0, 0.025, c=1.0))
    4000.0
    """
    G_c = np.asarray(G_c, dtype=float)
    delta = np.asarray(delta, dtype=float)
    if np.any(delta <= 0.0):
        raise ValueError("delta must be > 0")
    return c * G_c / delta
