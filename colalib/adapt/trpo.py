"""Pure numerical kernels of the conjectural lookahead optimization (eq. CLO / opa): flat parameter views,
Fisher-vector products of a categorical policy, conjugate gradient, and the trust-region step.

Eq. (opa) maximizes g^T (theta' - theta) subject to 1/2 (theta' - theta)^T A (theta' - theta) <= delta, with
A the Hessian of the mean KL divergence at theta' = theta, i.e. the Fisher information of the policy:

    A = (1/N) sum_s J_s^T (diag(p_s) - p_s p_s^T) J_s,     J_s = d logits(s) / d theta,  p_s = softmax(logits(s)).

Its solution is theta' = theta + sqrt(2 delta / (g^T A^-1 g)) A^-1 g; A^-1 g is found by conjugate gradient
with Fisher-vector products, never forming A. ``fisher_vector_product`` is the analytic product (a forward
JVP and a backward VJP through the logits); ``kl_fisher_vector_product`` is the textbook double-backprop of
the KL, kept as the reference implementation. Damping adds lambda * v.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import torch
from torch import nn
from torch.func import functional_call, jvp

# ----------------------------------------------------------------------------------------------------------
# Flat views of a named subset of parameters
# ----------------------------------------------------------------------------------------------------------


def select(module: nn.Module, which: str | Sequence[str] = "all") -> dict[str, nn.Parameter]:
    """Named parameters to adapt: ``"all"``, ``"head"`` (names starting with ``head.``) or explicit names."""
    named = dict(module.named_parameters())
    if which == "all":
        return named
    if which == "head":
        out = {k: v for k, v in named.items() if k.startswith("head.")}
    else:
        missing = [n for n in which if n not in named]
        if missing:
            raise ValueError(f"unknown parameter names {missing}; the module has {sorted(named)}")
        out = {n: named[n] for n in which}
    if not out:
        raise ValueError(f"parameter selection {which!r} is empty")
    return out


def get_flat(params: dict[str, torch.Tensor]) -> torch.Tensor:
    """Concatenate parameters into one flat vector (a copy)."""
    return torch.cat([p.detach().reshape(-1) for p in params.values()])


def set_flat(params: dict[str, torch.Tensor], flat: torch.Tensor) -> None:
    """Write a flat vector into the parameters, in place."""
    _check_size(params, flat)
    i = 0
    with torch.no_grad():
        for p in params.values():
            n = p.numel()
            p.copy_(flat[i:i + n].view_as(p))
            i += n


def add_flat(params: dict[str, torch.Tensor], flat: torch.Tensor, alpha: float = 1.0) -> None:
    """params += alpha * flat, in place."""
    _check_size(params, flat)
    i = 0
    with torch.no_grad():
        for p in params.values():
            n = p.numel()
            p.add_(flat[i:i + n].view_as(p), alpha=alpha)
            i += n


def _check_size(params, flat) -> None:
    n = sum(p.numel() for p in params.values())
    if flat.numel() != n:
        raise ValueError(f"flat vector has {flat.numel()} entries, the parameters {n}")


def unflatten(params: dict[str, torch.Tensor], flat: torch.Tensor) -> dict[str, torch.Tensor]:
    out, i = {}, 0
    for k, p in params.items():
        out[k] = flat[i:i + p.numel()].view_as(p)
        i += p.numel()
    return out


# ----------------------------------------------------------------------------------------------------------
# Fisher-vector products
# ----------------------------------------------------------------------------------------------------------


def fisher_vector_product(module: nn.Module, params: dict[str, torch.Tensor], obs: torch.Tensor,
                          v: torch.Tensor, damping: float = 0.0) -> torch.Tensor:
    """(A + damping I) v for the categorical policy ``module`` over the states ``obs`` (N, ...).

    Analytic: u = J v by a forward-mode JVP, w = (diag(p) - p p^T) u per state, A v = J^T w / N by a VJP.
    Only the parameters in ``params`` vary (the others are held fixed). v: flat (P,) -> (P,).
    """
    names = list(params)
    base = {k: p.detach() for k, p in params.items()}
    tangents = unflatten(params, v.detach())

    def logits_of(p):
        return functional_call(module, p, (obs,), strict=False)

    logits, u = jvp(logits_of, (base,), (tangents,))
    probs = torch.softmax(logits.detach(), dim=-1)
    w = probs * u - probs * (probs * u).sum(-1, keepdim=True)
    leaves = {k: base[k].clone().requires_grad_(True) for k in names}
    out = logits_of(leaves)
    grads = torch.autograd.grad(out, [leaves[k] for k in names], grad_outputs=w / obs.shape[0])
    fv = torch.cat([g.reshape(-1) for g in grads])
    return fv + damping * v


def mean_kl(module: nn.Module, obs: torch.Tensor, old_logits: torch.Tensor) -> torch.Tensor:
    """Mean over states of KL(pi_old(.|s) || pi_theta(.|s))."""
    logp_old = torch.log_softmax(old_logits, -1)
    logp = torch.log_softmax(module(obs), -1)
    return (logp_old.exp() * (logp_old - logp)).sum(-1).mean()


def categorical_kl(p_logits: torch.Tensor, q_logits: torch.Tensor) -> torch.Tensor:
    """KL(p || q) = sum_a p(a) (log p(a) - log q(a)) of the categorical distributions with these logits, per row
    (..., A) -> (...)."""
    logp, logq = torch.log_softmax(p_logits, -1), torch.log_softmax(q_logits, -1)
    return (logp.exp() * (logp - logq)).sum(-1)


def kl_fisher_vector_product(module: nn.Module, params: dict[str, torch.Tensor], obs: torch.Tensor,
                             v: torch.Tensor, damping: float = 0.0) -> torch.Tensor:
    """Reference: d/dtheta [ (d KL / d theta) . v ] at theta' = theta (double backprop), plus damping."""
    with torch.no_grad():
        old = module(obs)
    kl = mean_kl(module, obs, old)
    grads = torch.autograd.grad(kl, list(params.values()), create_graph=True)
    flat = torch.cat([g.reshape(-1) for g in grads])
    hv = torch.autograd.grad(flat @ v.detach(), list(params.values()))
    return torch.cat([g.reshape(-1) for g in hv]).detach() + damping * v


def dense_fisher(module: nn.Module, params: dict[str, torch.Tensor], obs: torch.Tensor) -> torch.Tensor:
    """The explicit Fisher (P, P) from per-state Jacobians (tests, tiny networks only)."""
    names = list(params)
    rows = []
    for s in range(obs.shape[0]):
        leaves = {k: params[k].detach().clone().requires_grad_(True) for k in names}
        logits = functional_call(module, leaves, (obs[s:s + 1],), strict=False)[0]
        J = torch.stack([torch.cat([g.reshape(-1) for g in torch.autograd.grad(
            logits[a], [leaves[k] for k in names], retain_graph=True)]) for a in range(logits.shape[0])])
        p = torch.softmax(logits.detach(), -1)
        rows.append(J.T @ (torch.diag(p) - torch.outer(p, p)) @ J)
    return torch.stack(rows).mean(0)


# ----------------------------------------------------------------------------------------------------------
# Conjugate gradient and the trust-region step
# ----------------------------------------------------------------------------------------------------------


def conjugate_gradient(Av: Callable[[torch.Tensor], torch.Tensor], b: torch.Tensor, iters: int = 10,
                       tol: float = 1e-10) -> torch.Tensor:
    """Solve A x = b for symmetric positive-definite A given only x -> A x. b: (P,) -> x: (P,)."""
    if iters < 1:
        raise ValueError(f"iters must be >= 1, got {iters}")
    x = torch.zeros_like(b)
    r = b.clone()
    p = r.clone()
    rr = r @ r
    for _ in range(iters):
        if rr <= tol:
            break
        Ap = Av(p)
        alpha = rr / (p @ Ap)
        x += alpha * p
        r -= alpha * Ap
        rr_new = r @ r
        p = r + (rr_new / rr) * p
        rr = rr_new
    return x


def trust_region_step(g: torch.Tensor, x: torch.Tensor, max_kl: float) -> tuple[torch.Tensor, float]:
    """The step of eq. (opa): sqrt(2 delta / (g^T x)) x with x = A^-1 g. Returns (step, scale).

    With x = A^-1 g exactly, 1/2 step^T A step = delta.
    """
    if max_kl <= 0:
        raise ValueError(f"max_kl (delta) must be > 0, got {max_kl}")
    gx = float(g @ x)
    if gx <= 0:
        return torch.zeros_like(x), 0.0
    scale = float(np.sqrt(2.0 * max_kl / gx))
    return scale * x, scale


BACKTRACK = 0.5
"""``line_search``'s step fraction per backtrack ..."""
MAX_BACKTRACKS = 10
"""... and the most backtracks before it gives up (a zero step)."""


def line_search(step: torch.Tensor, kl_at: Callable[[torch.Tensor], float],
                improvement_at: Callable[[torch.Tensor], float], max_kl: float, backtrack: float = BACKTRACK,
                max_backtracks: int = MAX_BACKTRACKS) -> tuple[torch.Tensor, int]:
    """Backtracking on the full step: the first fraction backtrack^k whose KL <= max_kl and whose surrogate
    improvement is positive. Returns (accepted step, k); a zero step if none is accepted."""
    for k in range(max_backtracks):
        s = step * backtrack ** k
        if kl_at(s) <= max_kl and improvement_at(s) > 0:
            return s, k
    return torch.zeros_like(step), max_backtracks


def kl_and_surrogate(module: nn.Module, params: dict[str, torch.Tensor], obs: torch.Tensor, actions: torch.Tensor,
                     weights: torch.Tensor):
    """``(kl_at, improvement_at)`` of a flat step s (P,) from the parameters' current values, for ``line_search``.

    ``kl_at(s)``: mean over the states ``obs`` (N, ...) of KL(pi_theta(.|s) || pi_theta+s(.|s)).
    ``improvement_at(s)``: the importance-sampled surrogate gain ``sum_i (ratio_i - 1) w_i`` with
    ratio_i = pi_theta+s(a_i|s_i) / pi_theta(a_i|s_i); ``actions`` and ``weights`` (N,) are aligned with ``obs``."""
    theta = get_flat(params)
    with torch.no_grad():
        old = torch.log_softmax(module(obs), -1)

    def logp(s):
        with torch.no_grad():
            return torch.log_softmax(functional_call(module, unflatten(params, theta + s), (obs,), strict=False), -1)

    def kl_at(s):
        return float((old.exp() * (old - logp(s))).sum(-1).mean())

    a = actions[:, None]

    def improvement_at(s):
        ratio = (logp(s).gather(1, a) - old.gather(1, a)).exp()[:, 0]
        return float(((ratio - 1) * weights).sum())

    return kl_at, improvement_at
