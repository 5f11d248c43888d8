"""The safety certificate (docs/certificate.md): constants, norms, thresholds, bounds and profiles.

* :mod:`.norms` - the norm registry: one object per certificate form (rows, soundness, threshold), :func:`get_norm`;
* :mod:`.theorem` - the safety constants and Theorem 1's formulas: ``xi_F(T)``, the MATI, the ultimate bound ``B``;
* :mod:`.core` - ``kappa`` per norm on numpy policy tables, :class:`Certificate` and its verdict;
* :mod:`.profiles` - the ``proven`` (default) and ``paper`` profiles;
* :mod:`.validated` - proof of the constants by interval arithmetic (python-flint);
* :mod:`.estimate` - the earlier sampling estimator of the constants (witness search, comparison).

``python -m sddc_gym.certificate constants --json`` prints a profile's constants.
"""

from .core import (
    CERT_TOL,
    Assessment,
    Certificate,
    certificate_rows,
    check_norm,
    is_sound,
    joint_chain_matrix,
    kappa,
    largest_certified_interval,
    norm_factor,
    paper_certificate_matrix,
    spectral_certificate,
)
from .norms import (
    BOUND_NORMS,
    FORMS,
    LIFTED_PROOF_FILES,
    NORM_MODES,
    NORMS,
    NOT_PROVEN,
    SOUND_NORMS,
    SPECTRAL,
    STATE_ROW_NORMS,
    CertificateForm,
    CertificateNorm,
    LiftedNorm,
    LiftedProof,
    NormMode,
    RowKind,
    get_norm,
    lifted_proofs,
)
from .profiles import DEFAULT_PROFILE, PROFILE_NAMES, Profile, get_profile, proven_constants, proven_record
from .theorem import SafetyConstants, mati, ultimate_bound, xi

__all__ = [
    "BOUND_NORMS",
    "CERT_TOL",
    "DEFAULT_PROFILE",
    "FORMS",
    "LIFTED_PROOF_FILES",
    "NORMS",
    "NORM_MODES",
    "NOT_PROVEN",
    "PROFILE_NAMES",
    "SOUND_NORMS",
    "SPECTRAL",
    "STATE_ROW_NORMS",
    "Assessment",
    "Certificate",
    "CertificateForm",
    "CertificateNorm",
    "LiftedNorm",
    "LiftedProof",
    "NormMode",
    "Profile",
    "RowKind",
    "SafetyConstants",
    "certificate_rows",
    "check_norm",
    "get_norm",
    "get_profile",
    "is_sound",
    "joint_chain_matrix",
    "kappa",
    "largest_certified_interval",
    "lifted_proofs",
    "mati",
    "norm_factor",
    "paper_certificate_matrix",
    "proven_constants",
    "proven_record",
    "spectral_certificate",
    "ultimate_bound",
    "xi",
]
