r"""Analytical reference solutions: Terzaghi, Mandel, Sneddon/Griffith and KGD.

This is the one module of exact solutions of the project. Tests, examples and benchmarks
import them from here. Every quantity is in SI units (Pa, m, s, m^2, Pa s, N/m, J/m^2).
The functions do **not** all share one sign convention: each docstring states its signs.
Formulas and reference numbers follow ``shared/reference/physics.md`` (§1.5, §2, §3).

Biot constants (plane strain, §3.1)
-----------------------------------
With Lamé constants :math:`\lambda, \mu`, Biot coefficient :math:`\alpha`, Biot modulus
:math:`M` (``math.inf`` for incompressible constituents) and mobility :math:`\kappa = k/\mu_f`:

* drained bulk moduli: :math:`K = \lambda + 2\mu/3` (3D), :math:`K_{2d} = \lambda + \mu`,
  oedometric :math:`K_v = \lambda + 2\mu`; Poisson :math:`\nu = \lambda/(2(\lambda+\mu))`;
* undrained bulk :math:`K_u = K + \alpha^2 M`, Skempton :math:`B = \alpha M/K_u`,
  undrained Poisson :math:`\nu_u = (3K_u - 2\mu)/(2(3K_u + \mu))`;
* consolidation coefficient (Terzaghi and Mandel alike)
  :math:`c = \kappa M K_v/(K_v + \alpha^2 M)`;
* loading efficiency :math:`\gamma_l = \alpha M/(K_v + \alpha^2 M)`;
* coupling strength :math:`\tau = \alpha^2 M/K_{2d}`.

The limits :math:`M\to\infty` are taken analytically (for example :math:`B = 1/\alpha`,
:math:`\nu_u = 1/2`, :math:`c = \kappa K_v/\alpha^2`).

Terzaghi (§3.2)
---------------
Column :math:`0 \le z \le H`, :math:`z` up from the fixed impermeable base, drained top
loaded at :math:`t = 0^+` by a compressive traction of magnitude :math:`\sigma_0`. With
:math:`\hat z = z/H`, :math:`T_v = c t/H^2`, :math:`m = 2k - 1`:

.. math::

    p = \gamma_l \sigma_0 \frac{4}{\pi} \sum_{k\ge1} \frac{(-1)^{k-1}}{m}
        \cos\frac{m\pi\hat z}{2} e^{-m^2\pi^2 T_v/4}.

At small :math:`T_v` the equivalent image series
:math:`p/p_0 = 1 - \sum_{n\ge0}(-1)^n[\operatorname{erfc}\frac{2n+\hat\zeta}{2\sqrt{T_v}}
+ \operatorname{erfc}\frac{2n+2-\hat\zeta}{2\sqrt{T_v}}]`, :math:`\hat\zeta = 1-\hat z`,
is used instead, so that the result stays exact for any :math:`T_v > 0`.

Mandel (§3.3)
-------------
Slab :math:`|x| \le a`, :math:`|z| \le b` squeezed by rigid frictionless plates with a
force :math:`2F` (:math:`F` per unit thickness on the quarter). :math:`\alpha_n` are the
positive roots of :math:`\tan\alpha_n = \frac{1-\nu}{\nu_u-\nu}\alpha_n`,
:math:`D_n = \alpha_n - \sin\alpha_n\cos\alpha_n`,
:math:`E_n = \exp(-\alpha_n^2 c t/a^2)`; then (Cheng & Detournay 1988)

.. math::

    p = \frac{2FB(1+\nu_u)}{3a} \sum_n \frac{\sin\alpha_n}{D_n}
        \left(\cos\frac{\alpha_n x}{a} - \cos\alpha_n\right) E_n,

and the displacements and :math:`\sigma_{zz}` given in the function docstrings.
:math:`\sigma_{xx} = \sigma_{xz} = 0` everywhere.

Sneddon/Griffith (§3.4, §2) and KGD (§3.5)
------------------------------------------
Plane strain, :math:`E' = E/(1-\nu^2)`: opening
:math:`w = (4pa/E')\sqrt{1-x^2/a^2}`, volume :math:`V = 2\pi p a^2/E'`,
:math:`K_I = p\sqrt{\pi a}`, critical pressure :math:`p_c = \sqrt{E' G_c/(\pi a)}`. The
toughness-dominated KGD fracture is the Sneddon crack at :math:`K_I = K_{Ic}` holding the
injected volume :math:`V = Q_0 t`.

References
----------
Cheng, A.H.-D., Detournay, E. (1988), IJNAMG 12:551-572 (Mandel).
Abousleiman, Y. et al. (1996), Géotechnique 46:187-195 (Mandel).
Sneddon, I.N. (1946), Proc. R. Soc. A 187:229-260.
Verruijt, A., *Theory and Problems of Poroelasticity* (Terzaghi).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import erfc, erfcx

__all__ = [
    "BiotConstants",
    "griffith_critical_pressure",
    "inclined_crack_critical_pressure",
    "inclined_crack_tractions",
    "kgd_toughness_length",
    "kgd_toughness_opening",
    "kgd_toughness_pressure",
    "mandel_degree_of_consolidation",
    "mandel_displacement_x",
    "mandel_displacement_z",
    "mandel_initial_pressure",
    "mandel_plate_displacement",
    "mandel_pressure",
    "mandel_roots",
    "mandel_sigma_zz",
    "max_hoop_stress_kink_angle",
    "plane_strain_modulus",
    "sneddon_critical_volume",
    "sneddon_opening",
    "sneddon_stress_intensity",
    "sneddon_volume",
    "sneddon_volume_controlled",
    "terzaghi_degree_of_consolidation",
    "terzaghi_displacement",
    "terzaghi_initial_pressure",
    "terzaghi_pressure",
    "terzaghi_settlement",
    "terzaghi_time_factor",
]

#: Exponent beyond which a series term is negligible: exp(-40) = 4.2e-18.
_NEGLIGIBLE_EXPONENT = 40.0
#: Largest number of Mandel terms a call may use (memory and time guard).
_MANDEL_MAX_TERMS = 1_000_000
#: Terms summed per block in the Mandel series, so memory stays O(points * block).
_MANDEL_BLOCK = 4096


def _scalar_or_array(values: NDArray[np.float64]) -> NDArray[np.float64] | np.float64:
    """Return a numpy scalar for 0-d input and the array otherwise."""
    return values[()]


# ------------------------------------------------------------------------------------------
# Biot constants
# ------------------------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class BiotConstants:
    r"""Material constants of linear Biot poroelasticity and the quantities derived from them.

    Examples
    --------
    The Mandel set of Mikelić, Wang & Wheeler (physics.md §3.3):

    >>> c = BiotConstants(lam=1.65e9, mu=2.475e9, alpha=1.0, biot_modulus=1 / 6.0606e-11,
    ...                   permeability=9.869e-14, viscosity=1e-3)
    >>> print(f"{c.K:.3e} {c.K_u:.4e} {c.nu:.3f} {c.nu_u:.3f} {c.B:.4f} {c.c:.6f}")
    3.300e+09 1.9800e+10 0.200 0.440 0.8333 0.465253
    """

    lam: float
    """First Lamé constant λ of the drained skeleton [Pa]."""
    mu: float
    """Shear modulus μ of the drained skeleton [Pa]."""
    alpha: float
    """Biot coefficient α, 0 <= α <= 1 [-]."""
    biot_modulus: float
    """Biot modulus M = 1/S [Pa]; ``math.inf`` for incompressible fluid and grains."""
    permeability: float
    """Intrinsic permeability k [m^2]."""
    viscosity: float
    """Fluid dynamic viscosity μ_f [Pa s]."""

    def __post_init__(self) -> None:
        if not self.mu > 0.0:
            raise ValueError(f"mu must be > 0 Pa, got {self.mu}")
        if not self.lam + 2.0 * self.mu / 3.0 > 0.0:
            raise ValueError(f"need K = lam + 2 mu/3 > 0, got lam={self.lam}, mu={self.mu}")
        if not 0.0 <= self.alpha <= 1.0:
            raise ValueError(f"alpha must lie in [0, 1], got {self.alpha}")
        if not self.biot_modulus > 0.0:
            raise ValueError(f"biot_modulus must be > 0 Pa (or inf), got {self.biot_modulus}")
        if self.alpha == 0.0 and math.isinf(self.biot_modulus):
            raise ValueError("alpha = 0 with biot_modulus = inf leaves the pressure undefined")
        if not (self.permeability > 0.0 and math.isfinite(self.permeability)):
            raise ValueError(f"permeability must be finite and > 0 m^2, got {self.permeability}")
        if not (self.viscosity > 0.0 and math.isfinite(self.viscosity)):
            raise ValueError(f"viscosity must be finite and > 0 Pa s, got {self.viscosity}")

    @classmethod
    def from_E_nu(
        cls,
        E: float,
        nu: float,
        *,
        alpha: float,
        biot_modulus: float,
        permeability: float,
        viscosity: float,
    ) -> BiotConstants:
        """Build the constants from the drained Young's modulus and Poisson ratio.

        Parameters
        ----------
        E : float
            Drained Young's modulus [Pa].
        nu : float
            Drained Poisson ratio, -1 < ν < 0.5 [-].
        alpha, biot_modulus, permeability, viscosity : float
            As the fields of the same name.

        Returns
        -------
        BiotConstants
            With λ = Eν/((1+ν)(1-2ν)) and μ = E/(2(1+ν)).

        Examples
        --------
        >>> c = BiotConstants.from_E_nu(1e9, 0.25, alpha=1.0, biot_modulus=math.inf,
        ...                             permeability=1e-15, viscosity=1e-3)
        >>> print(f"{c.lam:.1e} {c.mu:.1e} {c.nu:.2f} {c.nu_u:.2f} {c.B:.1f}")
        4.0e+08 4.0e+08 0.25 0.50 1.0
        """
        if not -1.0 < nu < 0.5:
            raise ValueError(f"nu must lie in (-1, 0.5), got {nu}")
        return cls(
            lam=E * nu / ((1.0 + nu) * (1.0 - 2.0 * nu)),
            mu=E / (2.0 * (1.0 + nu)),
            alpha=alpha,
            biot_modulus=biot_modulus,
            permeability=permeability,
            viscosity=viscosity,
        )

    @property
    def K(self) -> float:
        """Drained 3D bulk modulus λ + 2μ/3 [Pa]."""
        return self.lam + 2.0 * self.mu / 3.0

    @property
    def K_2d(self) -> float:
        """Drained plane-strain (in-plane) bulk modulus λ + μ [Pa]."""
        return self.lam + self.mu

    @property
    def K_v(self) -> float:
        """Drained oedometric (constrained) modulus λ + 2μ [Pa]."""
        return self.lam + 2.0 * self.mu

    @property
    def K_vu(self) -> float:
        """Undrained oedometric modulus K_v + α²M [Pa] (inf when M is inf)."""
        return self.K_v + self.alpha**2 * self.biot_modulus

    @property
    def E(self) -> float:
        """Drained Young's modulus 9Kμ/(3K + μ) [Pa]."""
        return 9.0 * self.K * self.mu / (3.0 * self.K + self.mu)

    @property
    def nu(self) -> float:
        """Drained Poisson ratio (3K - 2μ)/(2(3K + μ)) = λ/(2(λ + μ)) [-]."""
        return (3.0 * self.K - 2.0 * self.mu) / (2.0 * (3.0 * self.K + self.mu))

    @property
    def K_u(self) -> float:
        """Undrained 3D bulk modulus K + α²M [Pa] (inf when M is inf)."""
        return self.K + self.alpha**2 * self.biot_modulus

    @property
    def B(self) -> float:
        """Skempton coefficient αM/K_u = α/(K/M + α²) [-]; 1/α when M is inf."""
        return self.alpha / (self.K / self.biot_modulus + self.alpha**2)

    @property
    def nu_u(self) -> float:
        """Undrained Poisson ratio (3K_u - 2μ)/(2(3K_u + μ)) [-]; 1/2 when M is inf."""
        if math.isinf(self.K_u):
            return 0.5
        return (3.0 * self.K_u - 2.0 * self.mu) / (2.0 * (3.0 * self.K_u + self.mu))

    @property
    def kappa(self) -> float:
        """Mobility k/μ_f [m^2/(Pa s)]."""
        return self.permeability / self.viscosity

    @property
    def c_v(self) -> float:
        """Consolidation coefficient κMK_v/(K_v + α²M) [m^2/s]; κK_v/α² when M is inf."""
        return self.kappa * self.K_v / (self.K_v / self.biot_modulus + self.alpha**2)

    @property
    def c(self) -> float:
        """Mandel consolidation coefficient [m^2/s]; the same quantity as :attr:`c_v`.

        Equal to 2κB²μ(1-ν)(1+ν_u)²/(9(1-ν_u)(ν_u-ν)) (Cheng & Detournay 1988).
        """
        return self.c_v

    @property
    def gamma_l(self) -> float:
        """Loading efficiency αM/(K_v + α²M) [-]; 1/α when M is inf."""
        return self.alpha / (self.K_v / self.biot_modulus + self.alpha**2)

    @property
    def tau(self) -> float:
        """Coupling strength α²M/K_2d of Kim et al. [-]; inf when M is inf."""
        return self.alpha**2 * self.biot_modulus / self.K_2d


# ------------------------------------------------------------------------------------------
# Terzaghi
# ------------------------------------------------------------------------------------------


def _fourier_is_converged(tv: NDArray[np.float64], n_terms: int) -> NDArray[np.bool_]:
    """True where the first omitted Terzaghi term is below exp(-40)."""
    m = 2.0 * n_terms + 1.0
    return m**2 * np.pi**2 * tv / 4.0 >= _NEGLIGIBLE_EXPONENT


def _n_image_terms(tv_max: float) -> int:
    """Image terms so that erfc(n/sqrt(T_v)) < 1e-17 (erfc(6) = 2e-17)."""
    return math.ceil(6.0 * math.sqrt(tv_max)) + 2


def _ierfc(x: NDArray[np.float64]) -> NDArray[np.float64]:
    """First integral of erfc, ∫_x^∞ erfc = exp(-x²)/√π - x erfc(x), for x >= 0."""
    return np.exp(-(x**2)) * (1.0 / math.sqrt(math.pi) - x * erfcx(x))


def _terzaghi_p_hat(zh: NDArray[np.float64], tv: NDArray[np.float64], n_terms: int):
    """p/p0 at z/H = zh, T_v = tv (same shape, tv > 0)."""
    out = np.empty_like(zh)
    fourier = _fourier_is_converged(tv, n_terms)
    if np.any(fourier):
        z, t = zh[fourier, None], tv[fourier, None]
        k = np.arange(1, n_terms + 1)
        m = 2.0 * k - 1.0
        sign = np.where(k % 2 == 1, 1.0, -1.0)
        terms = sign / m * np.cos(m * np.pi * z / 2.0) * np.exp(-(m**2) * np.pi**2 * t / 4.0)
        out[fourier] = 4.0 / np.pi * terms.sum(axis=-1)
    image = ~fourier
    if np.any(image):
        zeta, t = 1.0 - zh[image, None], tv[image, None]
        n = np.arange(_n_image_terms(float(tv[image].max())))
        sign = np.where(n % 2 == 0, 1.0, -1.0)
        s = 2.0 * np.sqrt(t)
        terms = sign * (erfc((2.0 * n + zeta) / s) + erfc((2.0 * n + 2.0 - zeta) / s))
        out[image] = 1.0 - terms.sum(axis=-1)
    return out


def _terzaghi_int_hat(zh: NDArray[np.float64], tv: NDArray[np.float64], n_terms: int):
    """∫_0^{zh} p/p0 dẑ' (dimensionless, tv > 0)."""
    out = np.empty_like(zh)
    fourier = _fourier_is_converged(tv, n_terms)
    if np.any(fourier):
        z, t = zh[fourier, None], tv[fourier, None]
        k = np.arange(1, n_terms + 1)
        m = 2.0 * k - 1.0
        sign = np.where(k % 2 == 1, 1.0, -1.0)
        terms = sign / m**2 * np.sin(m * np.pi * z / 2.0) * np.exp(-(m**2) * np.pi**2 * t / 4.0)
        out[fourier] = 8.0 / np.pi**2 * terms.sum(axis=-1)
    image = ~fourier
    if np.any(image):
        zeta, t = 1.0 - zh[image, None], tv[image, None]
        n = np.arange(_n_image_terms(float(tv[image].max())))
        sign = np.where(n % 2 == 0, 1.0, -1.0)
        s = 2.0 * np.sqrt(t)
        terms = sign * (_ierfc((2.0 * n + zeta) / s) - _ierfc((2.0 * n + 2.0 - zeta) / s))
        out[image] = (1.0 - zeta[:, 0]) - s[:, 0] * terms.sum(axis=-1)
    return out


def _check_n_terms(n_terms: int) -> None:
    if int(n_terms) != n_terms or n_terms < 1:
        raise ValueError(f"n_terms must be a positive integer, got {n_terms}")


def _check_time(t: NDArray[np.float64]) -> None:
    if np.any(~np.isfinite(t)) or np.any(t < 0.0):
        raise ValueError("time must be finite and >= 0 s")


def terzaghi_time_factor(t: ArrayLike, *, height: float, consts: BiotConstants):
    """Dimensionless time T_v = c_v t / H² of Terzaghi's problem.

    Parameters
    ----------
    t : array_like
        Time since loading [s].
    height : float
        Column height H [m].
    consts : BiotConstants
        Material; uses :attr:`BiotConstants.c_v`.

    Returns
    -------
    numpy scalar or ndarray
        T_v [-].

    Examples
    --------
    >>> c = BiotConstants(lam=1.0, mu=1.0, alpha=1.0, biot_modulus=math.inf,
    ...                   permeability=1.0, viscosity=1.0)
    >>> float(terzaghi_time_factor(0.5, height=2.0, consts=c))
    0.375
    """
    t = np.asarray(t, dtype=float)
    return _scalar_or_array(consts.c_v * t / height**2)


def terzaghi_initial_pressure(*, load: float, consts: BiotConstants) -> float:
    """Undrained pressure p0 = γ_l σ0 just after loading [Pa].

    Parameters
    ----------
    load : float
        Magnitude σ0 of the compressive traction on the top [Pa] (positive = compression).
    consts : BiotConstants
        Material; uses :attr:`BiotConstants.gamma_l`.

    Returns
    -------
    float
        p0 [Pa], positive for a compressive load.

    Examples
    --------
    >>> c = BiotConstants(lam=1.0, mu=1.0, alpha=1.0, biot_modulus=3.0,
    ...                   permeability=1.0, viscosity=1.0)
    >>> terzaghi_initial_pressure(load=2.0, consts=c)
    1.0
    """
    return consts.gamma_l * load


def terzaghi_pressure(
    z: ArrayLike,
    t: ArrayLike,
    *,
    height: float,
    load: float,
    consts: BiotConstants,
    n_terms: int = 200,
):
    """Pore pressure of Terzaghi's 1D consolidation problem.

    Base z = 0 fixed and impermeable, top z = H drained (p = 0) and loaded from t = 0⁺ by a
    compressive traction of magnitude ``load``. Lateral sides on rollers, no flow.

    Parameters
    ----------
    z : array_like
        Height above the base, 0 <= z <= H [m].
    t : array_like
        Time since loading, >= 0 [s]; broadcast against ``z``.
    height : float
        Column height H [m].
    load : float
        Magnitude σ0 of the compressive top traction [Pa] (positive = compression).
    consts : BiotConstants
        Material.
    n_terms : int, optional
        Fourier terms. Where they would leave a truncation error above exp(-40) (small
        T_v: T_v < 1.0e-4 for the default), the equivalent short-time erfc image series is
        summed instead, so the result is exact to round-off for every t > 0.

    Returns
    -------
    numpy scalar or ndarray
        p(z, t) [Pa], positive (compression of the fluid). At t = 0 it is the undrained
        value p0 = γ_l σ0 for z < H and 0 at the drained top z = H.

    Examples
    --------
    >>> c = BiotConstants(lam=1.0, mu=1.0, alpha=1.0, biot_modulus=math.inf,
    ...                   permeability=1.0, viscosity=1.0)
    >>> t = 0.1 / c.c_v  # T_v = 0.1 for H = 1
    >>> print(f"{terzaghi_pressure(0.5, t, height=1.0, load=1.0, consts=c):.5f}")
    0.73565
    """
    _check_n_terms(n_terms)
    z, t = np.broadcast_arrays(np.asarray(z, dtype=float), np.asarray(t, dtype=float))
    _check_time(t)
    zh = np.asarray(z / height)
    if np.any(zh < 0.0) or np.any(zh > 1.0):
        raise ValueError("z must lie in [0, height]")
    tv = consts.c_v * t / height**2
    p_hat = np.where(zh < 1.0, 1.0, 0.0)  # t = 0: undrained state
    late = tv > 0.0
    p_hat[late] = _terzaghi_p_hat(zh[late], tv[late], int(n_terms))
    return _scalar_or_array(terzaghi_initial_pressure(load=load, consts=consts) * p_hat)


def terzaghi_degree_of_consolidation(Tv: ArrayLike, n_terms: int = 200):
    """Degree of consolidation U(T_v) = 1 - Σ 8/(m²π²) exp(-m²π²T_v/4), m = 2k-1.

    Parameters
    ----------
    Tv : array_like
        Time factor T_v = c_v t/H² >= 0 [-].
    n_terms : int, optional
        Fourier terms; at small T_v the exact short-time series
        U = 2√T_v [1/√π + 2 Σ_{n>=1} (-1)^n ierfc(n/√T_v)] is used instead (see
        :func:`terzaghi_pressure`).

    Returns
    -------
    numpy scalar or ndarray
        U in [0, 1]: 0 at T_v = 0, -> 1 as T_v -> ∞.

    Examples
    --------
    >>> print(f"{terzaghi_degree_of_consolidation(0.2):.5f}")
    0.50409
    """
    _check_n_terms(n_terms)
    tv = np.asarray(Tv, dtype=float)
    _check_time(tv)
    u = np.zeros_like(tv)
    late = tv > 0.0
    ones = np.ones(int(late.sum()))
    u[late] = 1.0 - _terzaghi_int_hat(ones, tv[late], int(n_terms))
    return _scalar_or_array(u)


def terzaghi_displacement(
    z: ArrayLike,
    t: ArrayLike,
    *,
    height: float,
    load: float,
    consts: BiotConstants,
    n_terms: int = 200,
):
    """Vertical displacement u_z(z, t) of Terzaghi's column, positive upward.

    From the uniform total stress σ_zz = -σ0 = K_v ∂u_z/∂z - α p:
    u_z(z, t) = (-σ0 z + α ∫_0^z p dz') / K_v.

    Parameters
    ----------
    z : array_like
        Height above the fixed base, 0 <= z <= H [m].
    t : array_like
        Time since loading, >= 0 [s].
    height, load, consts, n_terms
        As in :func:`terzaghi_pressure`.

    Returns
    -------
    numpy scalar or ndarray
        u_z [m]; negative (downward) under a compressive load. At t = 0 it is the
        undrained -σ0 z/(K_v + α²M).

    Examples
    --------
    >>> c = BiotConstants(lam=1.0, mu=1.0, alpha=1.0, biot_modulus=math.inf,
    ...                   permeability=1.0, viscosity=1.0)
    >>> print(f"{terzaghi_displacement(1.0, 1e6, height=1.0, load=3.0, consts=c):.6f}")
    -1.000000
    """
    _check_n_terms(n_terms)
    z, t = np.broadcast_arrays(np.asarray(z, dtype=float), np.asarray(t, dtype=float))
    _check_time(t)
    zh = np.asarray(z / height)
    if np.any(zh < 0.0) or np.any(zh > 1.0):
        raise ValueError("z must lie in [0, height]")
    tv = consts.c_v * t / height**2
    integral = zh.copy()  # t = 0: p = p0 everywhere below the top
    late = tv > 0.0
    integral[late] = _terzaghi_int_hat(zh[late], tv[late], int(n_terms))
    p0 = terzaghi_initial_pressure(load=load, consts=consts)
    u = (-load * zh + consts.alpha * p0 * integral) * height / consts.K_v
    return _scalar_or_array(u)


def terzaghi_settlement(
    t: ArrayLike,
    *,
    height: float,
    load: float,
    consts: BiotConstants,
    n_terms: int = 200,
):
    """Settlement of the loaded top, w(t) = -u_z(H, t), positive downward.

    w(t) = σ0H/(K_v + α²M) + σ0H (1/K_v - 1/(K_v + α²M)) U(T_v)  (physics.md §3.2).

    Parameters
    ----------
    t : array_like
        Time since loading, >= 0 [s].
    height, load, consts, n_terms
        As in :func:`terzaghi_pressure`.

    Returns
    -------
    numpy scalar or ndarray
        w [m], positive for a compressive load: σ0H/(K_v + α²M) at t = 0, σ0H/K_v as
        t -> ∞.

    Examples
    --------
    >>> c = BiotConstants(lam=1.0, mu=1.0, alpha=1.0, biot_modulus=3.0,
    ...                   permeability=1.0, viscosity=1.0)
    >>> [float(terzaghi_settlement(t, height=1.0, load=6.0, consts=c)) for t in (0.0, 1e6)]
    [1.0, 2.0]
    """
    tv = terzaghi_time_factor(t, height=height, consts=consts)
    u = terzaghi_degree_of_consolidation(tv, n_terms)
    instantaneous = load * height / consts.K_vu
    final = load * height / consts.K_v
    return instantaneous + (final - instantaneous) * u


# ------------------------------------------------------------------------------------------
# Mandel
# ------------------------------------------------------------------------------------------


@lru_cache(maxsize=32)
def _mandel_roots_cached(nu: float, nu_u: float, n: int) -> NDArray[np.float64]:
    slope = (1.0 - nu) / (nu_u - nu)
    j = np.arange(n, dtype=float)
    lo = j * np.pi
    hi = lo + np.pi / 2.0
    sign = np.where(j % 2 == 0, 1.0, -1.0)
    # g = (-1)^j (sin a - slope a cos a) is < 0 on the open left end of (jπ, jπ + π/2) and
    # = 1 at the right end, with a single sign change: bisect all brackets at once.
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        negative = sign * (np.sin(mid) - slope * mid * np.cos(mid)) < 0.0
        lo = np.where(negative, mid, lo)
        hi = np.where(negative, hi, mid)
    roots = 0.5 * (lo + hi)
    roots.setflags(write=False)
    return roots


def mandel_roots(nu: float, nu_u: float, n: int) -> NDArray[np.float64]:
    """First ``n`` positive roots of tan α = ((1 - ν)/(ν_u - ν)) α.

    One root lies in each interval (jπ, jπ + π/2), j = 0, 1, ...; all are found together
    by bisection of sin α - ((1-ν)/(ν_u-ν)) α cos α on these brackets, to round-off.

    Parameters
    ----------
    nu : float
        Drained Poisson ratio ν [-].
    nu_u : float
        Undrained Poisson ratio ν_u, ν < ν_u <= 1/2 [-].
    n : int
        Number of roots.

    Returns
    -------
    ndarray
        α_1 < α_2 < ... < α_n, shape (n,).

    Examples
    --------
    >>> print(", ".join(f"{r:.6f}" for r in mandel_roots(0.2, 0.44, 3)))
    1.352522, 4.647934, 7.815616
    """
    if not nu < nu_u <= 0.5:
        raise ValueError(f"need nu < nu_u <= 0.5, got nu={nu}, nu_u={nu_u}")
    if int(n) != n or n < 1:
        raise ValueError(f"n must be a positive integer, got {n}")
    return _mandel_roots_cached(float(nu), float(nu_u), int(n)).copy()


def _pressure_term(r: NDArray[np.float64], xh: NDArray[np.float64]) -> NDArray[np.float64]:
    """(sin α_n/D_n)(cos(α_n x/a) - cos α_n)."""
    return np.sin(r) / (r - np.sin(r) * np.cos(r)) * (np.cos(r * xh) - np.cos(r))


def _sin_cos_term(r: NDArray[np.float64], xh: NDArray[np.float64]) -> NDArray[np.float64]:
    """sin α_n cos α_n/D_n (independent of position; broadcast by the caller)."""
    return np.sin(r) * np.cos(r) / (r - np.sin(r) * np.cos(r))


def _ux_term(r: NDArray[np.float64], xh: NDArray[np.float64]) -> NDArray[np.float64]:
    """(cos α_n/D_n) sin(α_n x/a)."""
    return np.cos(r) / (r - np.sin(r) * np.cos(r)) * np.sin(r * xh)


def _szz_term(r: NDArray[np.float64], xh: NDArray[np.float64]) -> NDArray[np.float64]:
    """(sin α_n/D_n) cos(α_n x/a)."""
    return np.sin(r) / (r - np.sin(r) * np.cos(r)) * np.cos(r * xh)


def _mandel_series(
    xh: NDArray[np.float64],
    t: NDArray[np.float64],
    *,
    a: float,
    consts: BiotConstants,
    n_terms: int,
    term,
) -> NDArray[np.float64]:
    """Σ_n term(α_n, xh) exp(-α_n² c t/a²) for t > 0, summed in blocks of terms.

    ``n_terms`` is raised where needed so that the first omitted exponential is below
    exp(-40) at the smallest t.
    """
    _check_n_terms(n_terms)
    tn = consts.c * t / a**2
    n_needed = math.ceil(math.sqrt(_NEGLIGIBLE_EXPONENT / float(tn.min())) / np.pi) + 1
    n = max(int(n_terms), n_needed)
    if n > _MANDEL_MAX_TERMS:
        raise ValueError(
            f"c t/a^2 = {float(tn.min()):.3e} needs {n} Mandel terms; use t = 0 for the "
            "t = 0+ state"
        )
    roots = _mandel_roots_cached(float(consts.nu), float(consts.nu_u), n)
    total = np.zeros(xh.shape)
    for start in range(0, n, _MANDEL_BLOCK):
        r = roots[start : start + _MANDEL_BLOCK]
        total += np.sum(term(r, xh[..., None]) * np.exp(-(r**2) * tn[..., None]), axis=-1)
    return total


def _mandel_prepare(x: ArrayLike, t: ArrayLike, a: float):
    x, t = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(t, dtype=float))
    _check_time(t)
    xh = np.asarray(x / a)
    late = t > 0.0
    return xh, t, late


def mandel_initial_pressure(*, a: float, force: float, consts: BiotConstants) -> float:
    """Mandel's undrained pressure p0 = F B (1 + ν_u)/(3a) at t = 0⁺ [Pa].

    Parameters
    ----------
    a : float
        Half-width of the slab [m].
    force : float
        Magnitude F of the compressive force per unit thickness on the quarter (half
        plate) [N/m]; the whole specimen carries 2F.
    consts : BiotConstants
        Material.

    Returns
    -------
    float
        p0 [Pa], positive for a compressive force.

    Examples
    --------
    >>> c = BiotConstants(lam=1.65e9, mu=2.475e9, alpha=1.0, biot_modulus=1 / 6.0606e-11,
    ...                   permeability=9.869e-14, viscosity=1e-3)
    >>> print(f"{mandel_initial_pressure(a=100.0, force=6e8, consts=c):.4e}")
    2.4000e+06
    """
    return force * consts.B * (1.0 + consts.nu_u) / (3.0 * a)


def mandel_pressure(
    x: ArrayLike,
    t: ArrayLike,
    *,
    a: float,
    force: float,
    consts: BiotConstants,
    n_terms: int = 200,
):
    """Pore pressure p(x, t) of Mandel's problem.

    p = (2FB(1+ν_u)/(3a)) Σ_n (sin α_n/D_n)(cos(α_n x/a) - cos α_n) E_n.

    Parameters
    ----------
    x : array_like
        Horizontal coordinate from the centre, |x| <= a [m] (p is even in x).
    t : array_like
        Time since loading, >= 0 [s]; broadcast against ``x``.
    a : float
        Half-width of the slab [m]; x = ±a is drained and traction-free.
    force : float
        Magnitude F of the compressive force per unit thickness on the quarter [N/m].
    consts : BiotConstants
        Material.
    n_terms : int, optional
        Series terms; raised automatically where c t/a² is so small that more are needed.

    Returns
    -------
    numpy scalar or ndarray
        p [Pa], positive for a compressive force. At t = 0 the undrained p0 for |x| < a and
        0 at |x| = a.

    Examples
    --------
    >>> c = BiotConstants(lam=1.65e9, mu=2.475e9, alpha=1.0, biot_modulus=1 / 6.0606e-11,
    ...                   permeability=9.869e-14, viscosity=1e-3)
    >>> p = mandel_pressure(0.0, 500.0, a=100.0, force=6e8, consts=c)
    >>> print(f"{p / 2.4e6:.5f}")  # Mandel-Cryer overshoot
    1.05379
    """
    xh, t, late = _mandel_prepare(x, t, a)
    if np.any(np.abs(xh) > 1.0):
        raise ValueError("x must lie in [-a, a]")
    p0 = mandel_initial_pressure(a=a, force=force, consts=consts)
    p = np.where(np.abs(xh) < 1.0, p0, 0.0)
    if np.any(late):
        series = _mandel_series(xh[late], t[late], a=a, consts=consts, n_terms=n_terms,
                                term=_pressure_term)
        p[late] = 2.0 * p0 * series
    return _scalar_or_array(p)




def mandel_displacement_x(
    x: ArrayLike,
    t: ArrayLike,
    *,
    a: float,
    force: float,
    consts: BiotConstants,
    n_terms: int = 200,
):
    """Horizontal displacement u_x(x, t) of Mandel's problem.

    u_x = [Fν/(2μa) - (Fν_u/(μa)) Σ (sin α_n cos α_n/D_n) E_n] x
    + (F/μ) Σ (cos α_n/D_n) sin(α_n x/a) E_n.

    Parameters
    ----------
    x : array_like
        Horizontal coordinate from the centre, |x| <= a [m] (u_x is odd in x).
    t : array_like
        Time since loading, >= 0 [s].
    a, force, consts, n_terms
        As in :func:`mandel_pressure`.

    Returns
    -------
    numpy scalar or ndarray
        u_x [m], positive along +x: the slab bulges outward under compression. At t = 0 the
        undrained Fν_u x/(2μa); as t -> ∞ the drained Fν x/(2μa).

    Examples
    --------
    >>> c = BiotConstants(lam=1.65e9, mu=2.475e9, alpha=1.0, biot_modulus=1 / 6.0606e-11,
    ...                   permeability=9.869e-14, viscosity=1e-3)
    >>> print(f"{mandel_displacement_x(100.0, 0.0, a=100.0, force=6e8, consts=c):.4e}")
    5.3333e-02
    """
    xh, t, late = _mandel_prepare(x, t, a)
    if np.any(np.abs(xh) > 1.0):
        raise ValueError("x must lie in [-a, a]")
    mu, nu, nu_u = consts.mu, consts.nu, consts.nu_u
    u = np.asarray(force * nu_u * xh / (2.0 * mu))
    if np.any(late):
        kwargs = {"a": a, "consts": consts, "n_terms": n_terms}
        s1 = _mandel_series(xh[late], t[late], term=_sin_cos_term, **kwargs)
        s2 = _mandel_series(xh[late], t[late], term=_ux_term, **kwargs)
        u[late] = (force * nu / (2.0 * mu) - force * nu_u / mu * s1) * xh[late] + force / mu * s2
    return _scalar_or_array(u)


def mandel_displacement_z(
    z: ArrayLike,
    t: ArrayLike,
    *,
    a: float,
    force: float,
    consts: BiotConstants,
    n_terms: int = 200,
):
    """Vertical displacement u_z(z, t) of Mandel's problem (uniform in x).

    u_z = [-F(1-ν)/(2μa) + (F(1-ν_u)/(μa)) Σ (sin α_n cos α_n/D_n) E_n] z.

    Parameters
    ----------
    z : array_like
        Vertical coordinate from the mid-plane, |z| <= b [m].
    t : array_like
        Time since loading, >= 0 [s].
    a, force, consts, n_terms
        As in :func:`mandel_pressure`.

    Returns
    -------
    numpy scalar or ndarray
        u_z [m], positive along +z: negative at z > 0 (the slab is squeezed). At t = 0
        the undrained -F(1-ν_u)z/(2μa); as t -> ∞ the drained -F(1-ν)z/(2μa).

    Examples
    --------
    >>> c = BiotConstants(lam=1.65e9, mu=2.475e9, alpha=1.0, biot_modulus=1 / 6.0606e-11,
    ...                   permeability=9.869e-14, viscosity=1e-3)
    >>> print(f"{mandel_displacement_z(10.0, 25.0, a=100.0, force=6e8, consts=c):.4e}")
    -6.8670e-03
    """
    z, t = np.broadcast_arrays(np.asarray(z, dtype=float), np.asarray(t, dtype=float))
    _check_time(t)
    mu, nu_u = consts.mu, consts.nu_u
    slope = np.full(z.shape, -force * (1.0 - nu_u) / (2.0 * mu * a))
    late = t > 0.0
    if np.any(late):
        s1 = _mandel_series(np.zeros(int(late.sum())), t[late], a=a, consts=consts,
                            n_terms=n_terms, term=_sin_cos_term)
        slope[late] = -force * (1.0 - consts.nu) / (2.0 * mu * a) + (
            force * (1.0 - nu_u) / (mu * a) * s1
        )
    return _scalar_or_array(slope * z)


def mandel_plate_displacement(
    t: ArrayLike,
    *,
    a: float,
    b: float,
    force: float,
    consts: BiotConstants,
    n_terms: int = 200,
):
    """Displacement u_z(b, t) of the rigid top plate of Mandel's problem.

    Parameters
    ----------
    t : array_like
        Time since loading, >= 0 [s].
    a : float
        Half-width of the slab [m].
    b : float
        Half-height of the slab [m]; the top plate sits at z = b.
    force, consts, n_terms
        As in :func:`mandel_pressure`.

    Returns
    -------
    numpy scalar or ndarray
        u_z(b, t) [m], negative (downward). Use ``math.inf`` for t -> ∞.

    Examples
    --------
    >>> c = BiotConstants(lam=1.65e9, mu=2.475e9, alpha=1.0, biot_modulus=1 / 6.0606e-11,
    ...                   permeability=9.869e-14, viscosity=1e-3)
    >>> print(f"{mandel_plate_displacement(0.0, a=100.0, b=10.0, force=6e8, consts=c):.4e}")
    -6.7879e-03
    """
    t = np.asarray(t, dtype=float)
    out = np.empty(t.shape)
    infinite = np.isposinf(t)
    out[infinite] = -force * (1.0 - consts.nu) * b / (2.0 * consts.mu * a)
    finite = ~infinite
    out[finite] = mandel_displacement_z(np.full(int(finite.sum()), b), t[finite], a=a,
                                        force=force, consts=consts, n_terms=n_terms)
    return _scalar_or_array(out)


def mandel_degree_of_consolidation(
    t: ArrayLike, *, a: float, consts: BiotConstants, n_terms: int = 200
):
    """Mandel's degree of consolidation (u_z(b,t) - u_z(b,0))/(u_z(b,∞) - u_z(b,0)).

    Parameters
    ----------
    t : array_like
        Time since loading, >= 0 [s].
    a : float
        Half-width of the slab [m].
    consts, n_terms
        As in :func:`mandel_pressure`.

    Returns
    -------
    numpy scalar or ndarray
        U in [0, 1] [-]; independent of F and b.

    Examples
    --------
    >>> c = BiotConstants(lam=1.65e9, mu=2.475e9, alpha=1.0, biot_modulus=1 / 6.0606e-11,
    ...                   permeability=9.869e-14, viscosity=1e-3)
    >>> print(f"{mandel_degree_of_consolidation(25.0, a=100.0, consts=c):.4f}")
    0.0272
    """
    kwargs = {"a": a, "b": 1.0, "force": 1.0, "consts": consts, "n_terms": n_terms}
    u0 = mandel_plate_displacement(0.0, **kwargs)
    u_inf = mandel_plate_displacement(math.inf, **kwargs)
    return (mandel_plate_displacement(t, **kwargs) - u0) / (u_inf - u0)


def mandel_sigma_zz(
    x: ArrayLike,
    t: ArrayLike,
    *,
    a: float,
    force: float,
    consts: BiotConstants,
    n_terms: int = 200,
):
    """Total vertical stress σ_zz(x, t) of Mandel's problem, tension positive.

    σ_zz = -F/a - (2F(ν_u-ν)/(a(1-ν))) Σ (sin α_n/D_n) cos(α_n x/a) E_n
    + (2F/a) Σ (sin α_n cos α_n/D_n) E_n.  (σ_xx = σ_xz = 0.)

    Parameters
    ----------
    x : array_like
        Horizontal coordinate from the centre, |x| <= a [m].
    t : array_like
        Time since loading, >= 0 [s].
    a, force, consts, n_terms
        As in :func:`mandel_pressure`.

    Returns
    -------
    numpy scalar or ndarray
        σ_zz [Pa], negative (compressive) for a compressive force; its integral over
        0 <= x <= a is -F at every t. At t = 0 and as t -> ∞ it is uniform, -F/a.

    Examples
    --------
    >>> c = BiotConstants(lam=1.65e9, mu=2.475e9, alpha=1.0, biot_modulus=1 / 6.0606e-11,
    ...                   permeability=9.869e-14, viscosity=1e-3)
    >>> print(f"{mandel_sigma_zz(50.0, 0.0, a=100.0, force=6e8, consts=c):.3e}")
    -6.000e+06
    """
    xh, t, late = _mandel_prepare(x, t, a)
    if np.any(np.abs(xh) > 1.0):
        raise ValueError("x must lie in [-a, a]")
    nu, nu_u = consts.nu, consts.nu_u
    sigma = np.full(xh.shape, -force / a)
    if np.any(late):
        kwargs = {"a": a, "consts": consts, "n_terms": n_terms}
        s1 = _mandel_series(xh[late], t[late], term=_szz_term, **kwargs)
        s2 = _mandel_series(xh[late], t[late], term=_sin_cos_term, **kwargs)
        sigma[late] += -2.0 * force * (nu_u - nu) / (a * (1.0 - nu)) * s1 + 2.0 * force / a * s2
    return _scalar_or_array(sigma)


# ------------------------------------------------------------------------------------------
# Sneddon / Griffith
# ------------------------------------------------------------------------------------------


def plane_strain_modulus(E: float, nu: float) -> float:
    """Plane-strain modulus E' = E/(1 - ν²) [Pa].

    Parameters
    ----------
    E : float
        Young's modulus [Pa].
    nu : float
        Poisson ratio [-].

    Returns
    -------
    float
        E' [Pa].

    Examples
    --------
    >>> print(f"{plane_strain_modulus(13e9, 0.2):.4e}")
    1.3542e+10
    """
    if not -1.0 < nu < 0.5:
        raise ValueError(f"nu must lie in (-1, 0.5), got {nu}")
    return E / (1.0 - nu**2)


def sneddon_opening(x: ArrayLike, *, half_length: float, pressure: float, E: float, nu: float):
    """Total opening w(x) = (4pa/E')√(1 - x²/a²) of Sneddon's pressurised crack.

    Straight crack [-a, a] x {0} in an infinite plane-strain medium, uniform internal
    pressure and no far-field stress.

    Parameters
    ----------
    x : array_like
        Coordinate along the crack from its centre [m].
    half_length : float
        Half-length a [m].
    pressure : float
        Net internal pressure p [Pa], positive = pushing the faces apart.
    E, nu : float
        Young's modulus [Pa] and Poisson ratio [-].

    Returns
    -------
    numpy scalar or ndarray
        w [m] = u_y(x, 0⁺) - u_y(x, 0⁻), positive (open) for p > 0; 0 for |x| >= a.

    Examples
    --------
    >>> w = sneddon_opening(0.0, half_length=0.4, pressure=1e6, E=13e9, nu=0.2)
    >>> print(f"{w:.4e}")
    1.1815e-04
    """
    x = np.asarray(x, dtype=float)
    a = half_length
    ep = plane_strain_modulus(E, nu)
    inside = np.clip(1.0 - (x / a) ** 2, 0.0, None)
    return _scalar_or_array(4.0 * pressure * a / ep * np.sqrt(inside))


def sneddon_volume(*, half_length: float, pressure: float, E: float, nu: float) -> float:
    """Crack volume per unit thickness V = 2πpa²/E' = ∫ w dx [m^2].

    Parameters
    ----------
    half_length, pressure, E, nu : float
        As in :func:`sneddon_opening`.

    Returns
    -------
    float
        V [m^2], positive for p > 0.

    Examples
    --------
    >>> print(f"{sneddon_volume(half_length=0.4, pressure=1e6, E=13e9, nu=0.2):.4e}")
    7.4238e-05
    """
    return 2.0 * math.pi * pressure * half_length**2 / plane_strain_modulus(E, nu)


def sneddon_stress_intensity(
    *, half_length: float, pressure: float, normal_stress: float = 0.0
) -> float:
    """Mode-I stress intensity K_I = (p - σ_n)√(πa) [Pa √m].

    Parameters
    ----------
    half_length : float
        Half-length a [m].
    pressure : float
        Internal pressure p [Pa], positive = pushing the faces apart.
    normal_stress : float, optional
        Far-field total normal stress on the crack plane, **compression positive** [Pa].

    Returns
    -------
    float
        K_I [Pa √m]; negative means the crack would close (the formula is then invalid).

    Examples
    --------
    >>> print(f"{sneddon_stress_intensity(half_length=1.0 / math.pi, pressure=2.0):.3f}")
    2.000
    """
    return (pressure - normal_stress) * math.sqrt(math.pi * half_length)


def griffith_critical_pressure(
    *, half_length: float, E: float, nu: float, fracture_energy: float
) -> float:
    """Griffith critical pressure p_c = √(E'G_c/(πa)) of Sneddon's crack [Pa].

    Parameters
    ----------
    half_length : float
        Half-length a [m].
    E, nu : float
        Young's modulus [Pa] and Poisson ratio [-].
    fracture_energy : float
        Critical energy release rate G_c [J/m^2 = N/m].

    Returns
    -------
    float
        p_c [Pa] (net pressure, no far-field stress): K_I(p_c) = K_Ic = √(E'G_c).

    Examples
    --------
    >>> p = griffith_critical_pressure(half_length=0.4, E=13e9, nu=0.2, fracture_energy=100)
    >>> print(f"{p / 1e6:.3f} MPa")
    1.038 MPa
    """
    ep = plane_strain_modulus(E, nu)
    return math.sqrt(ep * fracture_energy / (math.pi * half_length))


def sneddon_critical_volume(
    *, half_length: float, E: float, nu: float, fracture_energy: float
) -> float:
    """Volume at which the crack starts to grow, V_c = √(4πG_c a³/E') [m^2].

    Parameters
    ----------
    half_length, E, nu, fracture_energy : float
        As in :func:`griffith_critical_pressure`.

    Returns
    -------
    float
        V_c [m^2] = :func:`sneddon_volume` at p = p_c.

    Examples
    --------
    >>> v = sneddon_critical_volume(half_length=0.1, E=1.0, nu=0.15, fracture_energy=1.0)
    >>> print(f"{v:.5f}")
    0.11083
    """
    ep = plane_strain_modulus(E, nu)
    return math.sqrt(4.0 * math.pi * fracture_energy * half_length**3 / ep)


def sneddon_volume_controlled(
    volume: ArrayLike, *, initial_half_length: float, E: float, nu: float, fracture_energy: float
):
    """Pressure and half-length of a crack filled with a prescribed volume (toughness regime).

    Below V_c the crack a0 does not grow, p = E'V/(2πa0²). Above, it grows at K_I = K_Ic:
    p = [2E'G_c²/(πV)]^(1/3), a = [E'V²/(4πG_c)]^(1/3). No leak-off, no far-field stress.

    Parameters
    ----------
    volume : array_like
        Crack volume per unit thickness V >= 0 [m^2].
    initial_half_length : float
        Initial half-length a0 [m].
    E, nu, fracture_energy : float
        As in :func:`griffith_critical_pressure`.

    Returns
    -------
    (pressure, half_length) : tuple of numpy scalar or ndarray
        p [Pa] and a [m].

    Examples
    --------
    >>> p, a = sneddon_volume_controlled(0.2, initial_half_length=0.1, E=1.0, nu=0.15,
    ...                                  fracture_energy=1.0)
    >>> print(f"{float(p):.4f} {float(a):.4f}")
    1.4822 0.1482
    """
    v = np.asarray(volume, dtype=float)
    if np.any(v < 0.0):
        raise ValueError("volume must be >= 0")
    ep = plane_strain_modulus(E, nu)
    gc, a0 = fracture_energy, initial_half_length
    vc = sneddon_critical_volume(half_length=a0, E=E, nu=nu, fracture_energy=gc)
    growing = v >= vc
    v_safe = np.where(growing, v, vc)
    a = np.where(growing, np.cbrt(ep * v_safe**2 / (4.0 * math.pi * gc)), a0)
    p_growing = np.cbrt(2.0 * ep * gc**2 / (math.pi * v_safe))
    p = np.where(growing, p_growing, ep * v / (2.0 * math.pi * a0**2))
    return _scalar_or_array(p), _scalar_or_array(a)


def inclined_crack_tractions(*, sx: float, sy: float, angle_deg: float) -> tuple[float, float]:
    """Normal and shear stress on a crack inclined at β to the x-axis (physics.md §2).

    σ_n = S_x sin²β + S_y cos²β, τ = (S_y - S_x) sin β cos β.

    Parameters
    ----------
    sx, sy : float
        Principal far-field stresses along x and y, **compression positive** [Pa].
    angle_deg : float
        Crack angle β from the x-axis, counter-clockwise [deg].

    Returns
    -------
    (sigma_n, tau) : tuple of float
        σ_n [Pa], compression positive, and the shear stress τ [Pa] with the sign of
        physics.md §2 (only |τ| enters the critical pressure).

    Examples
    --------
    >>> sn, tau = inclined_crack_tractions(sx=4.0, sy=0.0, angle_deg=30.0)
    >>> print(f"{sn:.3f} {tau:.3f}")
    1.000 -1.732
    """
    beta = math.radians(angle_deg)
    s, c = math.sin(beta), math.cos(beta)
    return sx * s**2 + sy * c**2, (sy - sx) * s * c


def inclined_crack_critical_pressure(
    *,
    half_length: float,
    E: float,
    nu: float,
    fracture_energy: float,
    sx: float,
    sy: float,
    angle_deg: float,
) -> float:
    """Critical pressure of an open, frictionless inclined crack under in-situ stress.

    With K_I = (p - σ_n)√(πa), K_II = τ√(πa) and (K_I² + K_II²)/E' = G_c:
    p_c = σ_n + √(E'G_c/(πa) - τ²)  (physics.md §2).

    Parameters
    ----------
    half_length, E, nu, fracture_energy : float
        As in :func:`griffith_critical_pressure`.
    sx, sy, angle_deg : float
        As in :func:`inclined_crack_tractions`; stresses **compression positive** [Pa].

    Returns
    -------
    float
        p_c [Pa], the absolute internal pressure (not net of σ_n).

    Raises
    ------
    ValueError
        If τ² >= E'G_c/(πa): the shear alone satisfies Griffith, no pressure threshold.

    Examples
    --------
    >>> p = inclined_crack_critical_pressure(half_length=0.4, E=13e9, nu=0.2,
    ...     fracture_energy=100.0, sx=2e6, sy=2e6, angle_deg=30.0)
    >>> print(f"{p / 1e6:.3f} MPa")
    3.038 MPa
    """
    sigma_n, tau = inclined_crack_tractions(sx=sx, sy=sy, angle_deg=angle_deg)
    p_c0 = griffith_critical_pressure(
        half_length=half_length, E=E, nu=nu, fracture_energy=fracture_energy
    )
    if tau**2 >= p_c0**2:
        raise ValueError(f"|tau| = {abs(tau):.4g} Pa >= sqrt(E'G_c/(pi a)) = {p_c0:.4g} Pa")
    return sigma_n + math.sqrt(p_c0**2 - tau**2)


def max_hoop_stress_kink_angle(k1: ArrayLike, k2: ArrayLike):
    """Kink angle θ0 of the maximum hoop-stress criterion, K_I sin θ + K_II(3cos θ - 1) = 0.

    θ0 = 2 arctan(-2K_II/(K_I + √(K_I² + 8K_II²))) (the root with the tensile maximum).

    Parameters
    ----------
    k1 : array_like
        Mode-I stress intensity K_I >= 0 [Pa √m].
    k2 : array_like
        Mode-II stress intensity K_II [Pa √m].

    Returns
    -------
    numpy scalar or ndarray
        θ0 [rad], measured from the crack plane, of opposite sign to K_II;
        -70.53° for pure positive mode II.

    Examples
    --------
    >>> print(f"{math.degrees(max_hoop_stress_kink_angle(0.0, 1.0)):.2f}")
    -70.53
    """
    k1, k2 = np.broadcast_arrays(np.asarray(k1, dtype=float), np.asarray(k2, dtype=float))
    if np.any(k1 < 0.0):
        raise ValueError("k1 must be >= 0 (closed cracks are outside this criterion)")
    r = np.sqrt(k1**2 + 8.0 * k2**2)
    denom = k1 + r
    ratio = np.divide(-2.0 * k2, denom, out=np.zeros_like(denom), where=denom > 0.0)
    return _scalar_or_array(2.0 * np.arctan(ratio))


# ------------------------------------------------------------------------------------------
# KGD, toughness-dominated regime
# ------------------------------------------------------------------------------------------


def kgd_toughness_length(
    t: ArrayLike, *, E: float, nu: float, toughness: float, injection_rate: float
):
    """Half-length ℓ(t) = (E'Q0 t/(2√π K_Ic))^(2/3) of a toughness-dominated KGD fracture.

    Zero-viscosity limit: a Sneddon crack at K_I = K_Ic with uniform pressure, holding the
    injected volume Q0 t (no leak-off, no far-field stress). It equals GEOS's
    ℓ = 0.9324 X^(-1/6) (E'Q0³/(12μ))^(1/6) t^(2/3), where 0.9324 rounds (8/π²)^(1/3).

    Parameters
    ----------
    t : array_like
        Time since the start of injection [s].
    E, nu : float
        Young's modulus [Pa] and Poisson ratio [-].
    toughness : float
        Fracture toughness K_Ic [Pa √m].
    injection_rate : float
        Total injection rate Q0 per unit thickness into both wings [m^2/s].

    Returns
    -------
    numpy scalar or ndarray
        ℓ [m].

    Examples
    --------
    >>> ell = kgd_toughness_length(100.0, E=30e9, nu=0.25, toughness=1e6, injection_rate=1e-4)
    >>> print(f"{ell:.3f}")
    20.123
    """
    t = np.asarray(t, dtype=float)
    _check_time(t)
    ep = plane_strain_modulus(E, nu)
    volume_scale = ep * injection_rate * t / (2.0 * math.sqrt(math.pi) * toughness)
    return _scalar_or_array(np.cbrt(volume_scale) ** 2)


def kgd_toughness_pressure(
    t: ArrayLike, *, E: float, nu: float, toughness: float, injection_rate: float
):
    """Uniform net pressure p = K_Ic/√(πℓ) of a toughness-dominated KGD fracture [Pa].

    Parameters
    ----------
    t : array_like
        Time since the start of injection, > 0 [s].
    E, nu, toughness, injection_rate : float
        As in :func:`kgd_toughness_length`.

    Returns
    -------
    numpy scalar or ndarray
        Net pressure (fluid pressure minus the far-field closure stress) [Pa], positive.

    Examples
    --------
    >>> p = kgd_toughness_pressure(100.0, E=30e9, nu=0.25, toughness=1e6, injection_rate=1e-4)
    >>> print(f"{p:.4e}")
    1.2577e+05
    """
    if np.any(np.asarray(t) <= 0.0):
        raise ValueError("t must be > 0 s (the pressure is singular at t = 0)")
    ell = kgd_toughness_length(t, E=E, nu=nu, toughness=toughness, injection_rate=injection_rate)
    return toughness / np.sqrt(np.pi * ell)


def kgd_toughness_opening(
    t: ArrayLike, *, E: float, nu: float, toughness: float, injection_rate: float
):
    """Opening at the wellbore w0 = 4K_Ic√ℓ/(√π E') of a toughness-dominated KGD fracture [m].

    Parameters
    ----------
    t : array_like
        Time since the start of injection [s].
    E, nu, toughness, injection_rate : float
        As in :func:`kgd_toughness_length`.

    Returns
    -------
    numpy scalar or ndarray
        w0 [m], positive; w(x) = w0 √(1 - x²/ℓ²) along the fracture.

    Examples
    --------
    >>> w0 = kgd_toughness_opening(100.0, E=30e9, nu=0.25, toughness=1e6, injection_rate=1e-4)
    >>> print(f"{w0:.4e}")
    3.1636e-04
    """
    ell = kgd_toughness_length(t, E=E, nu=nu, toughness=toughness, injection_rate=injection_rate)
    return 4.0 * toughness * np.sqrt(ell) / (math.sqrt(math.pi) * plane_strain_modulus(E, nu))
