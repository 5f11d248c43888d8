"""The co-design instance (docs/model.md, sections 4, 5 and 7).

A :class:`CodesignInstance` bundles the forklift MDP, the SDDC channel, the power
weight ``lambda``, the discount ``alpha``, the transmission interval ``T``, the
safety constants and the certificate norm. It reads and writes exactly the
instance file of docs/model.md, section 7.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from .._validation import check_nonnegative_scalar, check_not_boolean, check_open_unit, check_positive
from ..certificate import Certificate, NormMode, SafetyConstants, certificate_rows, check_norm, get_profile, mati
from ..channel import SDDCChannel
from ..files import read_json
from ..forklift import FiniteMDP, check_policy, discounted_cost, occupation_measure

#: Keys an instance file may carry (docs/model.md, section 7); "name"/"description"/"comment" are tolerated as metadata.
REQUIRED_KEYS = ("theta", "transitions", "cost", "power_cost", "alpha", "initial", "T")
OPTIONAL_KEYS = ("lambda", "safety", "norm", "profile", "bound_level", "r_safe")
META_KEYS = ("name", "description", "comment")
#: Largest discount factor the oracle accepts: the flow equations carry ``(1 - alpha) D0`` and the
#: occupation ``d = (1-alpha)(I - alpha P^T)^{-1} D0`` has condition number ~ ``1/(1-alpha)``; beyond
#: ``1 - 1e-6`` the LPs' 1e-10 tolerances swallow ``(1-alpha) D0`` and the answers are meaningless.
ALPHA_MAX = 1.0 - 1e-6


@dataclass(frozen=True)
class CodesignInstance:
    """One instance of the co-design oracle problem (Problem 2).

    :param mdp: the forklift MDP (``N`` states, ``M`` actions).
    :param channel: the SDDC channel (``N`` states, ``L`` power levels).
    :param weight: ``lambda >= 0``, weight of the power cost.
    :param alpha: discount factor in (0, 1).
    :param T: transmission interval ``> 0``.
    :param safety: constants of the safety theorem (defaults: the paper's L1 = L2 = 5, gamma1 = w_bar = 1).
    :param norm: the certificate norm, one of ``sddc_gym.certificate.NORM_MODES`` (docs/certificate.md).
    :param bound_level: ``b``: certified iff the ultimate bound ``B <= b`` (sound norms only), or ``None``.
    :param r_safe: radius of the safe set ``|x|_inf <= r_safe``.
    :param profile: name of the profile the instance was made from (metadata; ``None`` for none).
    """

    mdp: FiniteMDP
    channel: SDDCChannel
    weight: float = 1.0
    alpha: float = 0.8
    T: float = 0.05
    safety: SafetyConstants = field(default_factory=SafetyConstants)
    norm: NormMode = "aggregated"
    bound_level: float | None = None
    r_safe: float = 0.5
    profile: str | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.mdp, FiniteMDP):
            raise ValueError(f"mdp: must be a FiniteMDP, got {type(self.mdp).__name__}")
        if not isinstance(self.channel, SDDCChannel):
            raise ValueError(f"channel: must be an SDDCChannel, got {type(self.channel).__name__}")
        if self.mdp.n_states != self.channel.n_states:
            raise ValueError(
                f"channel: outage table has {self.channel.n_states} states but the MDP has {self.mdp.n_states}; they must agree on N"
            )
        if not isinstance(self.safety, SafetyConstants):
            raise ValueError(f"safety: must be a SafetyConstants, got {type(self.safety).__name__}")
        object.__setattr__(self, "weight", check_nonnegative_scalar(check_not_boolean(self.weight, "lambda"), "lambda"))
        object.__setattr__(self, "alpha", check_open_unit(check_not_boolean(self.alpha, "alpha"), "alpha"))
        if self.alpha > ALPHA_MAX:
            raise ValueError(f"alpha: must be <= {ALPHA_MAX!r} (1 - 1e-6) for the oracle's LPs to be meaningful, got {self.alpha!r}")
        top = self.weight * float(np.max(self.channel.power_cost)) + float(np.max(self.mdp.cost))
        if not np.isfinite(top):
            raise ValueError(f"lambda: lambda * max(power_cost) + max(cost) overflows a float (lambda = {self.weight!r})")
        object.__setattr__(self, "T", check_positive(check_not_boolean(self.T, "T"), "T"))
        object.__setattr__(self, "norm", check_norm(self.norm))
        if self.profile is not None:
            get_profile(self.profile)  # validates the name
        # Builds (and so validates) the certificate: bound level, r_safe, norm.
        cert = Certificate(self.safety, self.norm, self.bound_level, self.r_safe)
        object.__setattr__(self, "bound_level", cert.bound_level)
        object.__setattr__(self, "r_safe", cert.r_safe)

    # ---- sizes and data views -------------------------------------------------
    @property
    def n_states(self) -> int:
        """``N``."""
        return self.mdp.n_states

    @property
    def n_actions(self) -> int:
        """``M``."""
        return self.mdp.n_actions

    @property
    def n_levels(self) -> int:
        """``L``."""
        return self.channel.n_levels

    @property
    def P(self) -> np.ndarray:
        """``P[a][s][s']``."""
        return self.mdp.transitions

    @property
    def theta(self) -> np.ndarray:
        """Outage table ``theta[s][l]``."""
        return self.channel.outage

    @property
    def certificate(self) -> Certificate:
        """The certificate this instance's constraint stands for."""
        return Certificate(self.safety, self.norm, self.bound_level, self.r_safe)

    @property
    def xi(self) -> float:
        """The small-gain threshold ``xi_F(T)`` of the norm (may be <= 0 for large ``T``)."""
        return self.certificate.xi(self.T, self.n_states)

    @property
    def threshold(self) -> float:
        """The constraint's right-hand side: ``kappa(pi, u) <= threshold`` (``xi_F(T)`` tightened by the bound level)."""
        return self.certificate.threshold(self.T, self.n_states)

    def bound(self, kappa_value: float) -> float | None:
        """Ultimate bound ``B`` on ``E|x|_inf`` at this ``T`` (``None`` for a printed norm, ``inf`` past ``xi_F``).

        :param kappa_value: a certificate value.
        """
        return self.certificate.bound(kappa_value, self.T, self.n_states)

    def with_T(self, T: float) -> CodesignInstance:
        """Copy with another transmission interval.

        :param T: new ``T > 0``.
        """
        return replace(self, T=T)

    def with_norm(self, norm: NormMode) -> CodesignInstance:
        """Copy with another certificate norm.

        :param norm: ``"aggregated"`` or ``"paper"``.
        """
        return replace(self, norm=norm)

    # ---- exact evaluation -----------------------------------------------------
    def check_policies(self, forklift_policy: Any, power_policy: Any) -> tuple[np.ndarray, np.ndarray]:
        """Validate a policy pair; returns float arrays ``(pi, u)``.

        :param forklift_policy: ``pi[s][a]``, shape ``(N, M)``, rows stochastic.
        :param power_policy: ``u[s][l]``, shape ``(N, L)``, rows stochastic.
        """
        pi = check_policy(forklift_policy, (self.n_states, self.n_actions), "forklift_policy")
        u = check_policy(power_policy, (self.n_states, self.n_levels), "power_policy")
        return np.array(pi), np.array(u)

    def kappa(self, forklift_policy: Any, power_policy: Any) -> float:
        """Certificate value ``kappa(pi, u)`` in this instance's norm mode.

        :param forklift_policy: ``pi[s][a]``.
        :param power_policy: ``u[s][l]``.
        """
        pi, u = self.check_policies(forklift_policy, power_policy)
        return float(np.max(certificate_rows(self.P, self.theta, pi, u, self.norm)))

    def cost(self, forklift_policy: Any, power_policy: Any) -> float:
        """Normalised discounted cost ``J(pi, u)`` (``forklift.discounted_cost``).

        :param forklift_policy: ``pi[s][a]``.
        :param power_policy: ``u[s][l]``.
        """
        return discounted_cost(self.mdp, self.channel, forklift_policy, power_policy, self.alpha, self.weight)

    def occupation(self, forklift_policy: Any) -> np.ndarray:
        """Discounted state occupation ``d`` of a forklift policy.

        :param forklift_policy: ``pi[s][a]``.
        """
        pi = check_policy(forklift_policy, (self.n_states, self.n_actions), "forklift_policy")
        return occupation_measure(self.mdp, pi, self.alpha)

    def is_certified(self, forklift_policy: Any, power_policy: Any, tol: float = 0.0) -> bool:
        """``kappa(pi, u) <= threshold + tol`` (and, for a sound norm, a finite bound ``B``).

        :param forklift_policy: ``pi[s][a]``.
        :param power_policy: ``u[s][l]``.
        :param tol: absolute slack.
        """
        pi, u = self.check_policies(forklift_policy, power_policy)
        return self.certificate.assess(self.P, self.theta, pi, u, self.T, tol=tol).certified

    def mati_of(self, kappa_value: float) -> float:
        """The largest ``T`` certifying ``kappa_value``: the MATI ``tau*(kappa)`` of the norm (0 when none).

        With a bound level it is the largest ``T`` whose threshold admits ``kappa_value``.

        :param kappa_value: a certificate value ``>= 0``.
        """
        if self.bound_level is None:
            return float(mati(kappa_value, self.safety, self.certificate.factor(self.n_states), lower=self.certificate.sound))
        return self.certificate.largest_T(float(kappa_value), self.n_states)

    # ---- file format ------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """The docs/model.md, section 7 instance object (all keys written)."""
        s = self.safety
        return {
            "theta": self.theta.tolist(),
            "transitions": self.P.tolist(),
            "cost": self.mdp.cost.tolist(),
            "power_cost": self.channel.power_cost.tolist(),
            "lambda": self.weight,
            "alpha": self.alpha,
            "initial": self.mdp.initial.tolist(),
            "T": self.T,
            "safety": s.to_dict(),
            "norm": self.norm,
            **({"bound_level": self.bound_level} if self.bound_level is not None else {}),
            **({"r_safe": self.r_safe} if self.r_safe != 0.5 else {}),
            **({"profile": self.profile} if self.profile is not None else {}),
        }

    def to_json(self, path: str | Path) -> None:
        """Write :meth:`to_dict` as JSON.

        :param path: destination file.
        """
        from ..files import atomic_write_text

        atomic_write_text(path, json.dumps(self.to_dict(), indent=2) + "\n")

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], profile: str | None = None) -> CodesignInstance:
        """Build from an instance object (docs/model.md, section 7).

        Without a profile the file keeps its meaning: ``kappa <= xi(T)`` in its ``norm`` (default
        ``aggregated``) with its ``safety`` constants or the paper's. A ``"profile"`` key (or the
        ``profile`` argument, used where the file names none) fills in ``safety``, ``norm``, ``T``
        and ``bound_level`` where the file leaves them out; explicit keys win.

        :param data: mapping with ``theta``, ``transitions``, ``cost``, ``power_cost``,
            ``alpha``, ``initial``, ``T`` and optional ``lambda``, ``safety``, ``norm``,
            ``profile``, ``bound_level``, ``r_safe``.
        :param profile: a profile name to fill in what the file leaves out (the file's own
            ``"profile"`` key wins).
        :raises ValueError: one line naming the offending field and rule.
        """
        if not isinstance(data, Mapping):
            raise ValueError(f"instance: must be a JSON object, got {type(data).__name__}")
        prof_name = data.get("profile", profile)
        prof = get_profile(prof_name) if prof_name is not None else None
        required = [k for k in REQUIRED_KEYS if not (k == "T" and prof is not None)]
        missing = [k for k in required if k not in data]
        if missing:
            raise ValueError(f"instance: missing required key(s) {', '.join(missing)}")
        unknown = sorted(set(data) - set(REQUIRED_KEYS) - set(OPTIONAL_KEYS) - set(META_KEYS))
        if unknown:
            raise ValueError(f"instance: unknown key(s) {', '.join(unknown)}")
        for key in ("theta", "transitions", "cost", "power_cost", "initial", "alpha", "T", "lambda", "bound_level", "r_safe"):
            if key in data:
                _reject_booleans(data[key], key)
        mdp = FiniteMDP(transitions=data["transitions"], cost=data["cost"], initial=data["initial"])
        channel = SDDCChannel(outage=data["theta"], power_cost=data["power_cost"])
        safety_raw = data.get("safety", None)
        if safety_raw is None:
            safety = prof.constants if prof is not None else SafetyConstants()
        else:
            safety = SafetyConstants.from_dict(dict(safety_raw) if isinstance(safety_raw, Mapping) else safety_raw)
        norm = data.get("norm", prof.norm if prof is not None else "aggregated")
        check_norm(norm)
        if "bound_level" in data:
            bound_level = data["bound_level"]
        elif prof is not None and norm == prof.norm:
            bound_level = prof.bound_level
        else:
            bound_level = None
        return cls(
            mdp=mdp,
            channel=channel,
            weight=data.get("lambda", 1.0),
            alpha=data["alpha"],
            T=data["T"] if prof is None else data.get("T", prof.T),  # without a profile, T is a required key
            safety=safety,
            norm=norm,
            bound_level=bound_level,
            r_safe=data.get("r_safe", prof.r_safe if prof is not None else 0.5),
            profile=prof_name,
        )

    @classmethod
    def from_json(cls, source: Any, profile: str | None = None) -> CodesignInstance:
        """Read an instance file (or an already parsed mapping).

        :param source: path to a JSON file, or already parsed JSON (anything but an object is refused).
        :param profile: profile filling in what the file leaves out (see :meth:`from_dict`).
        :raises ValueError: missing file, bad JSON or invalid content (one line).
        """
        if not isinstance(source, str | Path):  # parsed JSON of any type: from_dict checks it is an object
            return cls.from_dict(source, profile)
        data = read_json(source, "instance", "an instance file")
        return cls.from_dict(data, profile)


def _reject_booleans(value: Any, field: str) -> None:
    """Booleans are not numbers (JSON ``true`` would read as 1): refuse them anywhere inside ``value``.

    Iterative, so a deeply nested value cannot overflow the stack.

    :param value: a parsed JSON value.
    :param field: the key, for the message.
    :raises ValueError: one line naming the field.
    """
    stack = [value]
    while stack:
        v = stack.pop()
        if isinstance(v, (bool, np.bool_)):
            raise ValueError(f"{field}: must hold numbers, got the boolean {v!r}")
        if isinstance(v, (list, tuple)):
            stack.extend(v)
