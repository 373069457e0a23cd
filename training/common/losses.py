"""The paper's modified losses (docs/models.md §6): focal BCE for the detector, FCE for the SDSN.

Both are written from logits with ``logsigmoid`` / ``log_softmax`` so that they stay finite
and have finite gradients for any logit; the focal factors ``(1 - p̂)^τ`` are computed as
``exp(τ log(1 - p̂))`` with ``log(1 - p̂)`` itself taken in log space.
"""

from __future__ import annotations

import math
from typing import Literal

import torch
import torch.nn.functional as F

from lidar_pitch_device import validate as v

Reduction = Literal["none", "mean", "sum"]
REDUCTIONS: tuple[str, ...] = ("none", "mean", "sum")

#: Probabilities are clamped to ``[eps, 1 - eps]`` in :func:`focal_bce` (the probability form).
PROB_EPS = 1e-7


def _reduce(loss: torch.Tensor, reduction: Reduction) -> torch.Tensor:
    v.one_of(reduction, REDUCTIONS, "reduction")
    if reduction == "mean":
        return loss.mean()
    if reduction == "sum":
        return loss.sum()
    return loss


def _check_tau(tau: float) -> None:
    v.non_negative(tau, "tau")


def focal_bce(p_hat: torch.Tensor, p: torch.Tensor, tau: float, reduction: Reduction = "mean") -> torch.Tensor:
    """FBCE of the paper (§3.1, docs/models.md §6) on probabilities.

    ``FBCE(p, p̂) = −[ p (1 − p̂)^τ log p̂ + (1 − p) p̂^τ log(1 − p̂) ]``; ``τ = 0`` gives the
    plain binary cross entropy. ``p̂`` is clamped to ``[PROB_EPS, 1 − PROB_EPS]``; prefer
    :func:`focal_bce_with_logits` in training.

    :param p_hat: predicted probabilities ``p̂`` in ``[0, 1]``.
    :param p: targets ``p`` in ``[0, 1]`` (soft targets allowed), broadcastable to ``p_hat``.
    :param tau: focal coefficient ``τ >= 0``.
    :param reduction: ``none`` (element-wise), ``mean`` or ``sum``.
    """
    _check_tau(tau)
    q = p_hat.clamp(PROB_EPS, 1.0 - PROB_EPS)
    log_q, log_1mq = torch.log(q), torch.log1p(-q)
    return _reduce(_fbce_from_logs(log_q, log_1mq, p, tau), reduction)


def focal_bce_with_logits(
    logits: torch.Tensor, p: torch.Tensor, tau: float, reduction: Reduction = "mean"
) -> torch.Tensor:
    """FBCE with ``p̂ = σ(z)``, numerically stable: ``log p̂ = logσ(z)``, ``log(1 − p̂) = logσ(−z)``.

    :param logits: ``z``, any real values.
    :param p: targets in ``[0, 1]``, broadcastable to ``logits``.
    :param tau: focal coefficient ``τ >= 0`` (``0``: plain BCE with logits).
    :param reduction: ``none``, ``mean`` or ``sum``.
    """
    _check_tau(tau)
    return _reduce(_fbce_from_logs(F.logsigmoid(logits), F.logsigmoid(-logits), p, tau), reduction)


def _fbce_from_logs(log_q: torch.Tensor, log_1mq: torch.Tensor, p: torch.Tensor, tau: float) -> torch.Tensor:
    # FBCE = −[ p (1 − p̂)^τ log p̂ + (1 − p) p̂^τ log(1 − p̂) ],   (1 − p̂)^τ = exp(τ log(1 − p̂))
    if tau == 0.0:
        return -(p * log_q + (1.0 - p) * log_1mq)
    w_pos = torch.exp(tau * log_1mq)
    w_neg = torch.exp(tau * log_q)
    return -(p * w_pos * log_q + (1.0 - p) * w_neg * log_1mq)


def fce_loss(
    logits: torch.Tensor,
    target: torch.Tensor,
    mu: float,
    tau: float,
    reduction: Reduction = "mean",
) -> torch.Tensor:
    """FCE of the SDSN (paper §3.2.2, docs/models.md §6): uniform mixing plus a focal factor.

    ``q_i = (1 − μ) p_i + μ / n``,   ``FCE = −Σ_i q_i (1 − p̂_i)^τ log p̂_i``, with ``p̂ =
    softmax(logits)``. ``μ = 0, τ = 0`` is the ordinary cross entropy. ``log p̂`` comes from
    ``log_softmax`` and ``log(1 − p̂_i) = logsumexp_{j≠i} z_j − logsumexp_j z_j``, so the loss
    and its gradient stay finite even where ``p̂_i`` rounds to 1.

    :param logits: ``(B, n)`` class scores, ``n >= 2``.
    :param target: ``(B,)`` class indices (``p`` one-hot) or ``(B, n)`` probabilities ``p``.
    :param mu: uniform-mixing coefficient ``μ`` in ``[0, 1]``.
    :param tau: focal coefficient ``τ >= 0``.
    :param reduction: over the batch: ``none`` (``(B,)``), ``mean`` or ``sum``.
    """
    v.require(logits.ndim == 2 and logits.shape[1] >= 2, "logits", f"must be (B, n >= 2), got {tuple(logits.shape)}")
    v.finite(mu, "mu")
    v.require(0.0 <= mu <= 1.0, "mu", f"must lie in [0, 1], got {mu!r}")
    _check_tau(tau)
    n = logits.shape[1]
    p = _as_probabilities(target, logits)
    q = (1.0 - mu) * p + mu / n
    log_p_hat = F.log_softmax(logits, dim=1)
    per_class = q * log_p_hat
    if tau != 0.0:
        per_class = per_class * torch.exp(tau * _log_one_minus_softmax(logits))
    return _reduce(-per_class.sum(dim=1), reduction)


def _as_probabilities(target: torch.Tensor, logits: torch.Tensor) -> torch.Tensor:
    n = logits.shape[1]
    if target.ndim == 1:
        v.require(
            not target.is_floating_point() and target.shape[0] == logits.shape[0],
            "target",
            "class indices must be an integer tensor of shape (B,)",
        )
        v.require(bool(((target >= 0) & (target < n)).all()), "target", f"class indices must lie in [0, {n})")
        return F.one_hot(target.long(), n).to(logits.dtype)
    v.require(target.shape == logits.shape, "target", f"probabilities must have shape {tuple(logits.shape)}")
    return target.to(logits.dtype)


def _log_one_minus_softmax(logits: torch.Tensor) -> torch.Tensor:
    # log(1 − p̂_i) = log Σ_{j≠i} e^{z_j} − log Σ_j e^{z_j}
    n = logits.shape[1]
    eye = torch.eye(n, dtype=torch.bool, device=logits.device)
    others = logits.unsqueeze(1).expand(-1, n, -1).masked_fill(eye, -math.inf)
    return torch.logsumexp(others, dim=2) - torch.logsumexp(logits, dim=1, keepdim=True)
