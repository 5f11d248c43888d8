"""The certificate norms: one object per certificate form, the registry :data:`NORMS` and :func:`get_norm`.

A policy pair ``(pi, u)`` has the forklift chain ``P_pi[s][s'] = sum_a pi[s][a] P[a][s][s']`` and the
effective outage ``theta_eff[s] = sum_l u[s][l] theta[s][l]``. A *norm* says which rows of those the
certificate value ``kappa = max(rows)`` is taken over, whether the written proof implies its
condition, and the threshold ``kappa`` is held to (docs/certificate.md):

=======================  ==============================================================  ========  =====  ===========
name                     row                                                             ``F``     sound  proof
=======================  ==============================================================  ========  =====  ===========
``next_state``           ``s``: ``sum_s' P_pi[s][s'] theta_eff[s']``                     1         yes    section 3
``aggregated_factor``    ``s'``: ``sum_s P_pi[s][s'] theta_eff[s]``                      ``N``     yes    section 4
``aggregated``           the same rows (the first release's default)                     1         no     section 5.1
``paper``                ``(s', l')``: ``u[s'][l'] sum_s P_pi[s][s'] sum_l theta[s][l]``  1         no     section 5.1
``lifted``               the ``next_state`` rows, held to the lifted proof's ``kappa*(T)``  --        yes    section 12
=======================  ==============================================================  ========  =====  ===========

and the spectral form (:data:`SPECTRAL`, section 4), whose factor depends on the policy: evaluation
only, not a row norm, so neither instances nor the oracle nor the learners take it.

**One definition, two array libraries.** :meth:`CertificateNorm.rows` is written with operations that
numpy arrays and torch tensors share (``@``, ``.T``, ``.sum(axis)``, ``*``, ``[:, None]``), so
:func:`sddc_gym.certificate.certificate_rows` (numpy) and
``baselines.learners.certificate_torch.certificate_rows_torch`` (torch, differentiable) evaluate this one
definition; this module imports neither torch nor any caller.

**Names are the identity.** Instance files, YAML configs, CLI flags and saved models keep the string
``name``; code resolves it here, once, with :func:`get_norm`, and asks the object (``sound``,
``row_kind``, ``factor``, ``threshold``, ...) instead of comparing names.

**The lifted norm** has the ``next_state`` rows but not Theorem 1's threshold: its ``kappa*(T)`` and
its bound ``B`` are read from the shipped proof records (:data:`LIFTED_PROOF_FILES`, written by
``python -m sddc_gym.certificate.lifted``), each a proof at one ``T``; at any other ``T`` it certifies
nothing (threshold :data:`NOT_PROVEN`).

**Adding a norm** is one subclass of :class:`CertificateNorm` decorated with :func:`register` (its
name, soundness flag, proof reference, row kind and rows; a threshold only if it is not
``xi_F(T)``), its name in :data:`NormMode`, and its tests (``tests/test_norms.py`` asks every
registered norm for an independent reference). Its ``row_kind`` tells the oracle which of the three
row shapes it builds; a norm of a new shape needs the oracle taught that shape.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from types import MappingProxyType
from typing import Any, Literal, TypeVar

import numpy as np

from .theorem import SafetyConstants, mati, ultimate_bound, xi

#: The names of the registered row norms (kept equal to :data:`NORMS` by ``tests/test_norms.py``).
NormMode = Literal["next_state", "aggregated_factor", "aggregated", "paper", "lifted"]
#: How a norm's rows couple ``pi`` and ``u``, the one property the oracle builds its constraints from:
#: ``"next"`` (row ``s``: ``pi[s]`` meets ``u[s']`` of the successor), ``"source"`` (row ``s'``: ``pi[s]``
#: meets ``u[s]`` of the same state), ``"pair"`` (rows per ``(s', l')``: ``u[s'][l']`` times a linear
#: function of ``pi``; the paper's printed form).
RowKind = Literal["next", "source", "pair"]
#: A numpy array or a torch tensor: the rows use only operations both support.
Array = Any
#: ``kappa <= threshold + CERT_TOL`` counts as certified (solvers land on the boundary up to ~1e-11).
CERT_TOL = 1e-9


def effective_outage(outage: Array, power_policy: Array) -> Array:
    """``theta_eff[s] = sum_l u[s][l] theta[s][l]`` (numpy or torch).

    The one place the two libraries take different operations: numpy keeps the ``einsum`` the package
    has always used, torch the product and sum its learners have always used. The two round
    differently (by an ulp), and either change would move every published ``kappa`` or training run.

    :param outage: ``theta[s][l]``, shape ``(N, L)``.
    :param power_policy: ``u[s][l]``, shape ``(N, L)``.
    """
    if isinstance(outage, np.ndarray) and isinstance(power_policy, np.ndarray):
        return np.einsum("sl,sl->s", power_policy, outage)
    return (power_policy * outage).sum(1)


@dataclass(frozen=True)
class CertificateForm:
    """What every certificate form owns: its name, its soundness flag and where its proof is.

    :param name: the public, serialisable identity.
    :param sound: whether the written proof (docs/certificate.md) implies the form's conclusion.
    :param proof: where that proof, or the counterexample to the printed form, is.
    :param summary: one line for tables and ``--help``.
    """

    name: str
    sound: bool
    proof: str
    summary: str


@dataclass(frozen=True)
class CertificateNorm(CertificateForm):
    """A row norm: ``kappa = max(rows(P_pi, theta, u))`` held to a threshold (``xi_F(T)`` by default).

    :param row_kind: the shape of the rows (:data:`RowKind`).
    """

    row_kind: RowKind

    def rows(self, chain: Array, outage: Array, power_policy: Array) -> Array:
        """The rows whose maximum is ``kappa``, from numpy arrays or torch tensors (the same operations on both).

        :param chain: the forklift chain ``P_pi[s][s']``, shape ``(N, N)``.
        :param outage: ``theta[s][l]``, shape ``(N, L)``.
        :param power_policy: ``u[s][l]``, shape ``(N, L)``.
        """
        raise NotImplementedError  # pragma: no cover - every registered norm defines it

    def kappa(self, chain: Array, outage: Array, power_policy: Array) -> Array:
        """``max`` of :meth:`rows` (a 0-d array or tensor; differentiable in torch).

        :param chain: ``P_pi``, shape ``(N, N)``.
        :param outage: ``theta``, shape ``(N, L)``.
        :param power_policy: ``u``, shape ``(N, L)``.
        """
        return self.rows(chain, outage, power_policy).max()

    @property
    def has_bound(self) -> bool:
        """Whether the proof gives an ultimate bound ``B`` (so a bound level may tighten the threshold)."""
        return self.sound

    @property
    def uses_constants(self) -> bool:
        """Whether the threshold and the bound are Theorem 1's formulas in the safety constants (the lifted norm's are not)."""
        return True

    @property
    def proven_intervals(self) -> tuple[float, ...] | None:
        """The intervals the norm certifies at, if only finitely many (``None``: its threshold is a formula in ``T``)."""
        return None

    def intervals_note(self) -> str:
        """``" (the <name> proof holds at T in {...} s only)"`` for a norm proven at finitely many intervals, else ``""``.

        For the one-line refusals of the CLIs: "the largest certifiable T" alone would suggest smaller ones work.
        """
        proven = self.proven_intervals
        return "" if proven is None else f" (the {self.name} proof holds at T in {{{', '.join(f'{t:g}' for t in proven)}}} s only)"

    @property
    def lower_w(self) -> bool:
        """Whether the threshold uses the lower constant ``w_lower`` of ``W`` (the proof's) or ``w_bar`` (the paper's)."""
        return self.sound

    def factor(self, n_states: int) -> float:
        """The factor ``F`` the proof charges for closing the loop through the scalar plant (1 unless overridden).

        :param n_states: ``N``.
        """
        return 1.0

    def xi(self, T: float, constants: SafetyConstants, n_states: int) -> float:
        """The small-gain threshold ``xi_F(T)``.

        :param T: transmission interval ``> 0``.
        :param constants: the safety constants.
        :param n_states: ``N``.
        """
        return float(xi(T, constants, self.factor(n_states), lower=self.lower_w))

    def threshold(self, T: float, constants: SafetyConstants, n_states: int, bound_level: float | None = None) -> float:
        """The largest certified ``kappa``: ``xi_F(T)``, tightened by a bound level ``b`` to ``B(kappa, T) <= b``,
        that is ``xi_F(T) - F gamma1 c0 (1 - e^{-L1 T}) / (L1 w b)``.

        :param T: transmission interval ``> 0``.
        :param constants: the safety constants.
        :param n_states: ``N``.
        :param bound_level: ``b``, or ``None`` for the plain small-gain threshold.
        :raises ValueError: a bound level for a norm without a bound.
        """
        base = self.xi(T, constants, n_states)
        if bound_level is None:
            return base
        if not self.has_bound:
            raise ValueError(f"bound_level: norm {self.name!r} has no ultimate bound (norms with one: {BOUND_NORMS})")
        c = constants
        F = self.factor(n_states)
        return base - F * c.gamma1 * c.offset * float(-np.expm1(-c.L1 * float(T))) / (c.L1 * c.w * bound_level)

    def bound(self, kappa_value: float, T: float, constants: SafetyConstants, n_states: int) -> float | None:
        """The ultimate bound ``B(kappa, T)`` (``inf`` when ``kappa >= xi_F(T)``); ``None`` for a norm without one.

        :param kappa_value: a certificate value in this norm.
        :param T: transmission interval.
        :param constants: the safety constants.
        :param n_states: ``N``.
        """
        if not self.has_bound:
            return None
        return float(ultimate_bound(kappa_value, T, constants, self.factor(n_states)))

    def mati(self, kappa_value: float, constants: SafetyConstants, n_states: int) -> float:
        """The largest ``T`` with ``kappa_value <= xi_F(T)`` (no bound level): the MATI ``tau*(kappa)``.

        :param kappa_value: a certificate value ``>= 0``.
        :param constants: the safety constants.
        :param n_states: ``N``.
        """
        return float(mati(kappa_value, constants, self.factor(n_states), lower=self.lower_w))

    def largest_T(
        self, kappa_value: float, constants: SafetyConstants, n_states: int, bound_level: float | None, T_max: float = 10.0
    ) -> float:
        """The largest ``T <= T_max`` whose threshold admits ``kappa_value`` (0 if none).

        Bisection: Theorem 1's threshold decreases in ``T``.

        :param kappa_value: a certificate value.
        :param constants: the safety constants.
        :param n_states: ``N``.
        :param bound_level: ``b`` or ``None``.
        :param T_max: the largest ``T`` considered.
        """
        lo, hi = 0.0, float(T_max)
        if self.threshold(1e-12, constants, n_states, bound_level) < kappa_value:
            return 0.0
        if self.threshold(hi, constants, n_states, bound_level) >= kappa_value:
            return hi
        for _ in range(200):
            mid = 0.5 * (lo + hi)
            if mid <= lo or mid >= hi:
                break
            if self.threshold(max(mid, 1e-300), constants, n_states, bound_level) >= kappa_value:
                lo = mid
            else:
                hi = mid
        return lo


_NORMS: dict[str, CertificateNorm] = {}
NormT = TypeVar("NormT", bound=type[CertificateNorm])


def register(**fields: Any) -> Callable[[NormT], NormT]:
    """Class decorator: instantiate the norm class with ``fields`` and add it to :data:`NORMS`.

    :param fields: the :class:`CertificateNorm` fields (``name``, ``sound``, ``proof``, ``summary``, ``row_kind``).
    :raises ValueError: a name registered twice.
    """

    def add(cls: NormT) -> NormT:
        norm = cls(**fields)
        if norm.name in _NORMS:
            raise ValueError(f"norm: {norm.name!r} is registered twice")
        _NORMS[norm.name] = norm
        return cls

    return add


@register(
    name="next_state",
    sound=True,
    proof="docs/certificate.md, section 3 (Theorem 1)",
    summary="max over source states of the expected outage at the next state; sound, F = 1",
    row_kind="next",
)
@dataclass(frozen=True)
class NextStateNorm(CertificateNorm):
    """Row ``s``: ``sum_s' P_pi[s][s'] theta_eff[s']``, the expected outage one step after ``s``."""

    def rows(self, chain: Array, outage: Array, power_policy: Array) -> Array:
        return chain @ effective_outage(outage, power_policy)


@dataclass(frozen=True)
class _InflowRows(CertificateNorm):
    """Row ``s'``: ``sum_s P_pi[s][s'] theta_eff[s]``, the outage-weighted inflow into ``s'``."""

    def rows(self, chain: Array, outage: Array, power_policy: Array) -> Array:
        return chain.T @ effective_outage(outage, power_policy)


@register(
    name="aggregated_factor",
    sound=True,
    proof="docs/certificate.md, section 4 (factor F = N)",
    summary="max over destination states of the outage-weighted inflow; sound with F = N",
    row_kind="source",
)
@dataclass(frozen=True)
class AggregatedFactorNorm(_InflowRows):
    """The inflow rows with the factor ``F = N`` the plant's sum over states costs."""

    def factor(self, n_states: int) -> float:
        return float(n_states)


@register(
    name="aggregated",
    sound=False,
    proof="not implied: docs/certificate.md, section 5.1 (counterexamples in tests/test_certificate_soundness.py)",
    summary="the inflow rows without the factor: the first release's default, printed, not a guarantee",
    row_kind="source",
)
@dataclass(frozen=True)
class AggregatedNorm(_InflowRows):
    """The inflow rows held to ``xi(T)`` with ``F = 1`` and ``w_bar``, as printed."""


@register(
    name="paper",
    sound=False,
    proof="not implied: docs/certificate.md, section 5.1 (counterexamples in tests/test_certificate_soundness.py)",
    summary="the paper's printed ||Pm diag(theta)||_inf: rows per (state, level), not a guarantee",
    row_kind="pair",
)
@dataclass(frozen=True)
class PaperNorm(CertificateNorm):
    """Row ``(s', l')``: ``u[s'][l'] sum_s P_pi[s][s'] sum_l theta[s][l]``, shape ``(N, L)``."""

    def rows(self, chain: Array, outage: Array, power_policy: Array) -> Array:
        return power_policy * (chain.T @ outage.sum(1))[:, None]


#: The lifted proof records on the safe set (package data, ``python -m sddc_gym.certificate.lifted``): the
#: default's intervals, and the intervals of the lifted factory ladder (``lifted_proof_rungs_r0.5.json``,
#: one proof per rung target, docs/factory.md). The records on smaller regions (``lifted_proof.json``,
#: ``lifted_proof_r0.25.json``) bound ``|x|`` only while it stays in those regions, so the norm does not take them.
LIFTED_PROOF_FILES: tuple[str, ...] = ("lifted_proof_T0.01_r0.5.json", "lifted_proof_r0.5.json", "lifted_proof_rungs_r0.5.json")
#: The threshold of the lifted norm at an interval it holds no proof for: below every ``kappa >= 0``.
NOT_PROVEN = -1.0


@dataclass(frozen=True)
class LiftedProof:
    """One proof of the lifted bound (docs/certificate.md, section 12): at ``T``, every pair with
    ``kappa_next <= kappa_star`` has ``E[|x(t)|_inf ; |x| stayed <= region on [0, t]] <= bound``.

    :param T: the interval it was proven at.
    :param region: the region's radius (the safe set's, 0.5).
    :param kappa_star: the largest certified next-state outage.
    :param bound: ``B`` at ``kappa_star`` (it holds for every smaller ``kappa``: the LMI is affine in the outage).
    :param level: the bound level ``b`` the bisection held ``B`` to.
    :param source: the record's file name.
    """

    T: float
    region: float
    kappa_star: float
    bound: float
    level: float
    source: str


@lru_cache(maxsize=1)
def lifted_proofs() -> tuple[LiftedProof, ...]:
    """The proofs of :data:`LIFTED_PROOF_FILES`, ordered by ``T`` (each record re-checked by ``tests/test_lifted_proof.py``)."""
    out = []
    for name in LIFTED_PROOF_FILES:
        rec = json.loads(resources.files("sddc_gym.data").joinpath(name).read_text())
        region = float(rec["region"]["radius"])
        for p in rec["proofs"]:
            if p.get("kappa_star") is not None and p.get("T") is not None:
                out.append(LiftedProof(float(p["T"]), region, float(p["kappa_star"]), float(p["B_at_kappa_star"]), float(p["level"]), name))
    return tuple(sorted(out, key=lambda p: p.T))


@register(
    name="lifted",
    sound=True,
    proof="docs/certificate.md, section 12 (the lifted sampled-data proof; records in sddc_gym/data)",
    summary="the next_state rows held to the lifted proof's kappa*(T); sound at the proven intervals only",
    row_kind="next",
)
@dataclass(frozen=True)
class LiftedNorm(NextStateNorm):
    """The ``next_state`` rows held to the threshold of the lifted proof (docs/certificate.md, section 12).

    Theorem 1's constants play no part: the proof linearises the arm along its reference, lifts one
    interval exactly and bounds the remainder in arb, so ``kappa*`` and ``B`` are numbers of a proof
    at one ``T`` (:func:`lifted_proofs`). Every pair with ``kappa <= kappa*`` gets the bound at
    ``kappa*``; at an interval without a proof nothing is certified.
    """

    @property
    def uses_constants(self) -> bool:
        """``False``: ``kappa*`` and ``B`` are the proof records' numbers."""
        return False

    def proof_at(self, T: float) -> LiftedProof | None:
        """The shipped proof at ``T`` (to a relative 1e-9) with the largest ``kappa*``, or ``None``.

        :param T: transmission interval.
        """
        at = [p for p in lifted_proofs() if math.isclose(float(T), p.T, rel_tol=1e-9, abs_tol=0.0)]
        return max(at, key=lambda p: p.kappa_star, default=None)

    @property
    def proven_intervals(self) -> tuple[float, ...] | None:
        """The intervals a proof is shipped for (ascending, each once)."""
        return tuple(sorted({p.T for p in lifted_proofs()}))

    def xi(self, T: float, constants: SafetyConstants, n_states: int) -> float:
        """``kappa*(T)`` less :data:`CERT_TOL` (so that a solver's ``+CERT_TOL`` stays inside the proof), or :data:`NOT_PROVEN`."""
        p = self.proof_at(T)
        return NOT_PROVEN if p is None else p.kappa_star - CERT_TOL

    def threshold(self, T: float, constants: SafetyConstants, n_states: int, bound_level: float | None = None) -> float:
        """:meth:`xi` where the proof's ``B`` meets the bound level (``B <= b``), else :data:`NOT_PROVEN`.

        :param T: transmission interval ``> 0``.
        :param constants: unused (the proof does not go through Theorem 1's constants).
        :param n_states: ``N`` (unused: the rows need no factor).
        :param bound_level: ``b``, or ``None``.
        """
        p = self.proof_at(T)
        if p is None or (bound_level is not None and p.bound > bound_level):
            return NOT_PROVEN
        return p.kappa_star - CERT_TOL

    def bound(self, kappa_value: float, T: float, constants: SafetyConstants, n_states: int) -> float | None:
        """The proof's ``B`` when ``kappa_value <= kappa*(T)``, else ``inf``.

        :param kappa_value: a certificate value.
        :param T: transmission interval.
        :param constants: unused.
        :param n_states: unused.
        """
        p = self.proof_at(T)
        return p.bound if p is not None and kappa_value <= p.kappa_star else math.inf

    def mati(self, kappa_value: float, constants: SafetyConstants, n_states: int) -> float:
        """The largest proven ``T`` whose ``kappa*`` admits ``kappa_value`` (0 if none).

        :param kappa_value: a certificate value.
        :param constants: unused.
        :param n_states: unused.
        """
        return self.largest_T(kappa_value, constants, n_states, None)

    def largest_T(
        self, kappa_value: float, constants: SafetyConstants, n_states: int, bound_level: float | None, T_max: float = 10.0
    ) -> float:
        """The largest proven ``T <= T_max`` whose threshold admits ``kappa_value`` (0 if none): a finite set, no bisection.

        :param kappa_value: a certificate value.
        :param constants: unused.
        :param n_states: unused.
        :param bound_level: ``b`` or ``None``.
        :param T_max: the largest ``T`` considered.
        """
        ok = [p.T for p in lifted_proofs() if T_max >= p.T and self.threshold(p.T, constants, n_states, bound_level) >= kappa_value]
        return max(ok, default=0.0)


@dataclass(frozen=True)
class SpectralForm(CertificateForm):
    """The spectral form (docs/certificate.md, section 4): ``rho(diag(theta_eff) P_pi)`` with ``F = max nu / min nu``.

    Its factor depends on the policy, so it is no fixed threshold on a row: evaluation only
    (:func:`sddc_gym.certificate.spectral_certificate`).
    """

    def value(self, chain: np.ndarray, theta_eff: np.ndarray, regularisation: float = 1e-9) -> tuple[float, float]:
        """``(rho', F)`` with ``diag(theta_eff) P_pi nu <= rho' nu`` and ``F = max nu / min nu``.

        ``nu`` is the Perron vector of ``diag(theta_eff) P_pi + eps 11^T`` (``eps = regularisation``),
        positive even when the chain is reducible, and ``rho'`` its Perron root.

        :param chain: ``P_pi``, shape ``(N, N)``.
        :param theta_eff: ``theta_eff``, shape ``(N,)``.
        :param regularisation: ``eps``.
        """
        n = chain.shape[0]
        mat = theta_eff[:, None] * chain + float(regularisation)
        vals, vecs = np.linalg.eig(mat)
        i = int(np.argmax(vals.real))
        nu = np.abs(vecs[:, i].real)
        rho = float(np.max(mat @ nu / nu))  # the exact sub-eigenvalue for this nu (>= the root, up to rounding)
        return rho, float(nu.max() / nu.min()) if n > 1 else 1.0


#: The spectral form (evaluation only; not in :data:`NORMS`).
SPECTRAL = SpectralForm(
    name="spectral",
    sound=True,
    proof="docs/certificate.md, section 4 (F = max nu / min nu)",
    summary="Perron root of diag(theta_eff) P_pi with a policy-dependent factor; evaluation only",
)
#: ``name -> norm`` of every row norm, in registration order (read-only).
NORMS: Mapping[str, CertificateNorm] = MappingProxyType(_NORMS)
#: Every certificate form, the row norms and the spectral form.
FORMS: Mapping[str, CertificateForm] = MappingProxyType({**_NORMS, SPECTRAL.name: SPECTRAL})
#: The row norms' names (CLI choices, instance files).
NORM_MODES: tuple[str, ...] = tuple(NORMS)
#: Norms whose condition the written proof implies.
SOUND_NORMS: tuple[str, ...] = tuple(name for name, norm in NORMS.items() if norm.sound)
#: Norms with an ultimate bound (a bound level may tighten their threshold).
BOUND_NORMS: tuple[str, ...] = tuple(name for name, norm in NORMS.items() if norm.has_bound)
#: Norms with one row per state (``(N,)`` rows); the others have ``(N, L)`` rows.
STATE_ROW_NORMS: tuple[str, ...] = tuple(name for name, norm in NORMS.items() if norm.row_kind != "pair")


def get_norm(name: object) -> CertificateNorm:
    """The registered norm called ``name``.

    :param name: a norm name, one of :data:`NORM_MODES`.
    :raises ValueError: ``norm: must be one of (...)``, one line; the spectral form is named as evaluation only.
    """
    if isinstance(name, str) and name in NORMS:
        return NORMS[name]
    if isinstance(name, str) and name in FORMS:
        raise ValueError(
            f"norm: {name!r} is evaluation only (sddc_gym.certificate.spectral_certificate), not a row norm; must be one of {NORM_MODES}"
        )
    raise ValueError(f"norm: must be one of {NORM_MODES}, got {name!r}")
