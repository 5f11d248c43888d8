"""A final projection of a learned policy pair onto the certificate (``ppo-certificate`` and ``ppo-certificate-mf``).

With a known model the projected pair meets the true certificate; with the estimated model (``-mf``) it meets
the pessimistic one, a 95 % confidence statement about the true model, not a proof.

PPO ends near, not on, the constrained optimum: its forklift rows keep some probability on costly
actions and its power rows some slack or some excess. Power does not move the forklift, so for a
fixed forklift policy ``pi`` the cost ``J`` and the ``next_state`` certificate rows are both linear
in ``u``; the cheapest ``u`` under the certificate is a linear program. The projection:

1. candidates ``pi``: the learned rows and their argmax (deterministic) version; only if no ``u`` certifies
   either, the least-``kappa`` forklift policy (:func:`least_kappa_pair`: per state the action whose row is
   least at the levels of least outage bound), so that an uncertifiable learned ``pi`` still leaves a
   certified candidate where the model allows one;
2. per candidate, the LP ``min_u sum_s d_pi(s) sum_{a,l} pi[s,a] u[s,l] c[s,a,l]`` subject to every
   certificate row ``<= threshold - margin``, where a row uses the confidence box of the transitions
   (:mod:`baselines.learners.model_estimate`; a point for a known model) through the LP dual of
   ``max_{lo <= q <= hi, sum q = 1} q . v``: ``min mu + hi . w - lo . z`` over ``w - z + mu = v``,
   ``w, z >= 0`` (no duality gap: the box meets the simplex), so the LP is exact;
3. keep the cheapest pair by the (estimated) ``J`` among the learned pair and the LP solutions whose
   certificate holds (if none holds: the least-``kappa`` pair, when its ``kappa`` is below the learned pair's),
   and write it into the policy network (obs mode ``forklift`` only) by a
   least-squares change of the action head's last layer at the ``N`` one-hot inputs; the written
   tables are read back and their certificate re-checked (closed form); if they drifted above it and the
   learned pair is not certified either, the LP is solved again with its rows held lower by twice the drift and
   written again (:data:`WRITE_TRIES` writes in all); a pair still above it restores the network.

``d_pi`` is the discounted occupation ``(1 - alpha) D0^T (I - alpha P_pi)^-1`` of the point estimates.
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
import scipy.sparse as sp
import torch
from scipy.optimize import linprog

from .certificate_torch import policy_tables
from .model_estimate import ConfidenceModel, pessimistic_kappa, pessimistic_rows


def occupation(P: np.ndarray, forklift_policy: np.ndarray, initial: np.ndarray, alpha: float) -> np.ndarray:
    """Discounted occupation ``(1 - alpha) D0^T (I - alpha P_pi)^-1``.

    :param P: ``(M, N, N)``.
    :param forklift_policy: ``(N, M)``.
    :param initial: ``(N,)``.
    :param alpha: discount.
    """
    P_pi = np.einsum("sa,ast->st", forklift_policy, P)
    n = P_pi.shape[0]
    return (1.0 - alpha) * np.linalg.solve((np.eye(n) - alpha * P_pi).T, initial)


def estimated_cost(conf: ConfidenceModel, forklift_policy: np.ndarray, power_policy: np.ndarray, alpha: float) -> float:
    """``J`` under the point estimates (``P_hat``, ``initial_hat``, ``cost_hat``).

    :param conf: the confidence model.
    :param forklift_policy: ``pi``.
    :param power_policy: ``u``.
    :param alpha: discount.
    """
    d = occupation(conf.P_hat, forklift_policy, conf.initial_hat, alpha)
    return float(np.einsum("s,sa,sl,sal->", d, forklift_policy, power_policy, conf.cost_hat))


def cheapest_power(
    conf: ConfidenceModel,
    forklift_policy: np.ndarray,
    threshold: float,
    alpha: float,
    margin: float = 1e-6,
    time_limit: float | None = None,
) -> np.ndarray | None:
    """The LP of the module docstring for a fixed ``pi``; ``None`` when infeasible (or not solved within ``time_limit``).

    :param conf: the confidence model (a point: ``P_lo = P_hi``, ``theta_hi = theta``).
    :param forklift_policy: ``pi``, ``(N, M)``.
    :param threshold: the certificate's right-hand side.
    :param alpha: discount.
    :param margin: the rows are held at ``threshold - margin``.
    :param time_limit: seconds for HiGHS (``None``: none); on the dense estimate of rung 64 one such LP ran for over
        10 minutes inside HiGHS (``model-based``, 8192 steps), so the learner passes its own solve limit.
    """
    m, n, _ = conf.P_lo.shape
    lv = conf.theta_hi.shape[1]
    rows = [(a, s) for s in range(n) for a in range(m) if forklift_policy[s, a] > 1e-12]
    r = len(rows)
    nu, o_mu, o_w = n * lv, n * lv, n * lv + r
    o_z = o_w + r * n
    n_var = o_z + r * n
    d = occupation(conf.P_hat, forklift_policy, conf.initial_hat, alpha)
    c = np.zeros(n_var)
    c[:nu] = (d[:, None] * np.einsum("sa,sal->sl", forklift_policy, conf.cost_hat)).ravel()
    # equalities: sum_l u[s,l] = 1; w_rj - z_rj + mu_r - sum_l u[j,l] theta_hi[j,l] = 0
    eq_r, eq_c, eq_v = [np.repeat(np.arange(n), lv)], [np.arange(nu)], [np.ones(nu)]
    k = np.arange(r * n)
    j = np.tile(np.arange(n), r)
    eq_r += [n + k, n + k, n + k, np.repeat(n + k, lv)]
    eq_c += [o_w + k, o_z + k, o_mu + np.repeat(np.arange(r), n), (j[:, None] * lv + np.arange(lv)).ravel()]
    eq_v += [np.ones(r * n), -np.ones(r * n), np.ones(r * n), -conf.theta_hi[j].ravel()]
    A_eq = sp.csr_matrix((np.concatenate(eq_v), (np.concatenate(eq_r), np.concatenate(eq_c))), shape=(n + r * n, n_var))
    b_eq = np.concatenate([np.ones(n), np.zeros(r * n)])
    A_ub = sp.lil_matrix((n, n_var))
    for i, (a, s) in enumerate(rows):
        p = forklift_policy[s, a]
        A_ub[s, o_mu + i] += p
        A_ub[s, o_w + i * n : o_w + (i + 1) * n] = p * conf.P_hi[a, s]
        A_ub[s, o_z + i * n : o_z + (i + 1) * n] = -p * conf.P_lo[a, s]
    bounds = [(0.0, 1.0)] * nu + [(None, None)] * r + [(0.0, None)] * (2 * r * n)
    options = {} if time_limit is None else {"time_limit": float(time_limit)}
    res = linprog(
        c, A_ub=A_ub.tocsr(), b_ub=np.full(n, threshold - margin), A_eq=A_eq, b_eq=b_eq, bounds=bounds, method="highs", options=options
    )
    if res.status == 1:  # HiGHS's time (or iteration) limit: no power policy for this forklift policy, said once
        warnings.warn(
            f"cheapest_power: HiGHS stopped at its limit ({res.message.strip()}); this forklift policy is skipped",
            RuntimeWarning,
            stacklevel=2,
        )
    if res.status != 0:
        return None
    u = np.clip(res.x[:nu].reshape(n, lv), 0.0, 1.0)
    return u / u.sum(axis=1, keepdims=True)


def _actor_head(policy: Any, obs: torch.Tensor) -> tuple[torch.Tensor, torch.nn.Linear]:
    """Latent of the actor at ``obs`` and the action head (SB3 ``ActorCriticPolicy``)."""
    features = policy.extract_features(obs, policy.pi_features_extractor)
    return policy.mlp_extractor.forward_actor(features), policy.action_net


def write_tables(policy: Any, forklift_policy: np.ndarray, power_policy: np.ndarray, floor: float = 1e-9) -> None:
    """Change the action head's last layer so that the one-hot inputs give these tables (least squares).

    :param policy: SB3 ``ActorCriticPolicy`` on ``MultiDiscrete([M, L])``, obs = one-hot of ``N`` states.
    :param forklift_policy: target ``pi``, ``(N, M)``.
    :param power_policy: target ``u``, ``(N, L)``.
    :param floor: probabilities below it are written as ``floor``.
    """
    n = forklift_policy.shape[0]
    target = np.log(np.clip(np.concatenate([forklift_policy, power_policy], axis=1), floor, None))
    with torch.no_grad():
        latent, head = _actor_head(policy, torch.eye(n, dtype=torch.float32, device=policy.device))
        now = head(latent).double().cpu().numpy()
        X = np.concatenate([latent.double().cpu().numpy(), np.ones((n, 1))], axis=1)
        delta = np.linalg.lstsq(X, target - now, rcond=None)[0]
        head.weight.add_(torch.as_tensor(delta[:-1].T, dtype=head.weight.dtype))
        head.bias.add_(torch.as_tensor(delta[-1], dtype=head.bias.dtype))


#: Writes of a projected pair when the learned pair is not certified itself: after a write whose tables drift
#: above the certificate, the LP is solved again with its rows held lower by twice the drift (the head's
#: least-squares fit is not exact when the latent features of the ``N`` one-hot inputs are rank-deficient;
#: measured: up to 3e-4 per probability on rung 64). A certified learned pair is kept after one failed write.
WRITE_TRIES = 4
#: Seconds HiGHS gets for one power LP of the projection. The LPs of a rung-64 learner take about 3 s (512 rows of a
#: stochastic policy, 65k variables), but on the leaderboard one of them (rung 64, seed 3, 10^6 steps) ran for over
#: 15 minutes inside HiGHS; past the limit that candidate is skipped with a warning, as an infeasible one is.
PROJECTION_LP_SECONDS = 60.0


def least_kappa_pair(conf: ConfidenceModel) -> tuple[np.ndarray, np.ndarray]:
    """Per state the level of least outage bound, and the action whose (pessimistic) row is then least.

    Every row is non-decreasing in ``v[s'] = sum_l u[s',l] theta_hi[s',l]`` entrywise (all terms non-negative),
    so the level of least ``theta_hi`` at every state makes every ``v`` entry least at once; with ``u`` fixed,
    row ``s`` depends on ``pi[s]`` only, so the per-state action makes every row least at once: the pair has
    the least ``kappa`` of all deterministic pairs. Ties go to the higher level (maximum power for bounds
    already made non-increasing in the level). Maximum power is not the answer in general: a level the learner
    rarely tried has a wide bound.

    :param conf: the confidence model (a known model as a point).
    """
    n, lv = conf.theta_hi.shape
    m = conf.P_lo.shape[0]
    level = lv - 1 - np.argmin(conf.theta_hi[:, ::-1], axis=1)
    u = np.eye(lv)[level]
    rows = np.stack([pessimistic_rows(conf, np.eye(m)[np.full(n, a)], u) for a in range(m)], axis=1)
    return np.eye(m)[np.argmin(rows, axis=1)], u


def project_policy(policy: Any, conf: ConfidenceModel, threshold: float, alpha: float, margin: float = 1e-6) -> dict[str, Any]:
    """Steps 1-3 of the module docstring, in place on ``policy`` (obs mode ``forklift``).

    :param policy: the SB3 policy.
    :param conf: the confidence model (known model: a point).
    :param threshold: the certificate's right-hand side.
    :param alpha: discount.
    :param margin: LP rows held at ``threshold - margin``.
    :return: ``{"chosen", "J_est", "kappa_bound"}`` of the pair kept: ``"learned"``, ``"projected"`` or, when no
        candidate meets the certificate, ``"least-kappa"`` (:func:`least_kappa_pair`, if its ``kappa`` is below the
        learned pair's; ``J_est`` is then that pair's estimate, else ``inf`` for an uncertified learned pair).
    """
    n = conf.theta_hi.shape[0]
    pi_l, u_l = policy_tables(policy, n)
    best = ("learned", pi_l, u_l)
    k_l = pessimistic_kappa(conf, pi_l, u_l)
    best_j = estimated_cost(conf, pi_l, u_l, alpha) if k_l <= threshold else np.inf
    greedy = np.eye(pi_l.shape[1])[np.argmax(pi_l, axis=1)]
    pi_s, u_s = least_kappa_pair(conf)
    for pi in (greedy, pi_l, pi_s):
        if pi is pi_s and np.isfinite(best_j):
            break  # the least-kappa forklift policy is only the fallback of a learned policy no power can certify
        u = cheapest_power(conf, pi, threshold, alpha, margin, PROJECTION_LP_SECONDS)
        if u is not None and pessimistic_kappa(conf, pi, u) <= threshold:
            j = estimated_cost(conf, pi, u, alpha)
            if j < best_j - 1e-9:
                best, best_j = ("projected", pi, u), j
    if not np.isfinite(best_j) and pessimistic_kappa(conf, pi_s, u_s) < k_l:
        best, best_j = ("least-kappa", pi_s, u_s), estimated_cost(conf, pi_s, u_s, alpha)  # nothing certifies: the safest pair
    if best[0] != "learned":
        limit = threshold if best[0] == "projected" else k_l
        saved = {k: v.clone() for k, v in policy.action_net.state_dict().items()}
        u, held, excess = best[2], margin, np.inf
        for _ in range(WRITE_TRIES):
            policy.action_net.load_state_dict(saved)
            write_tables(policy, best[1], u)
            pi_w, u_w = policy_tables(policy, n)
            excess = pessimistic_kappa(conf, pi_w, u_w) - limit
            if excess <= 0.0 or best[0] != "projected" or k_l <= threshold:
                break  # retried only when the learned pair, the one kept on failure, is not certified itself
            held += 2.0 * excess  # the write drifted above the rows by `excess`: hold the LP that much lower
            u_next = cheapest_power(conf, best[1], threshold, alpha, held, PROJECTION_LP_SECONDS)
            if u_next is None:
                break
            u = u_next
        if excess > 0.0:  # the written tables still fail: keep the learned pair
            policy.action_net.load_state_dict(saved)
            best, best_j = ("learned", pi_l, u_l), estimated_cost(conf, pi_l, u_l, alpha) if k_l <= threshold else np.inf
        else:
            best, best_j = (best[0], pi_w, u_w), estimated_cost(conf, pi_w, u_w, alpha)
    return {"chosen": best[0], "J_est": float(best_j), "kappa_bound": pessimistic_kappa(conf, best[1], best[2])}
