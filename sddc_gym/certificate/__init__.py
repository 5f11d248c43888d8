"""The safety certificate (docs/certificate.md): constants, norms, thresholds, bounds and profiles.

* :mod:`.core` - ``xi_F(T)``, the MATI, ``kappa`` per norm, the ultimate bound ``B``, :class:`Certificate`;
* :mod:`.profiles` - the ``proven`` (default) and ``paper`` profiles;
* :mod:`.validated` - proof of the constants by interval arithmetic (python-flint);
* :mod:`.estimate` - the earlier sampling estimator of the constants (witness search, comparison).

``python -m sddc_gym.certificate constants --json`` prints a profile's constants.
"""

from .core import (
    CERT_TOL,
    NORM_MODES,
    SOUND_NORMS,
    STATE_ROW_NORMS,
    Assessment,
    Certificate,
    NormMode,
    SafetyConstants,
    certificate_rows,
    check_norm,
    is_sound,
    joint_chain_matrix,
    kappa,
    largest_certified_interval,
    mati,
    norm_factor,
    paper_certificate_matrix,
    spectral_certificate,
    ultimate_bound,
    xi,
)
from .profiles import DEFAULT_PROFILE, PROFILE_NAMES, Profile, get_profile, proven_constants, proven_record

__all__ = [
    "CERT_TOL",
    "DEFAULT_PROFILE",
    "NORM_MODES",
    "PROFILE_NAMES",
    "SOUND_NORMS",
    "STATE_ROW_NORMS",
    "Assessment",
    "Certificate",
    "NormMode",
    "Profile",
    "SafetyConstants",
    "certificate_rows",
    "check_norm",
    "get_profile",
    "is_sound",
    "joint_chain_matrix",
    "kappa",
    "largest_certified_interval",
    "mati",
    "norm_factor",
    "paper_certificate_matrix",
    "proven_constants",
    "proven_record",
    "spectral_certificate",
    "ultimate_bound",
    "xi",
]
