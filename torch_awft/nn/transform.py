"""Windowed Fourier transform on (an)isotropic spectral bases: pure tensor functions.

Layer 4 (torch). Implements the WFT/AWFT descriptor of the authors' code (spec §10–§11) in the
cheaper O(N·K²) form given at the end of spec §10:

.. math::

    \\hat g_k = \\exp(-\\tau S\\,|\\lambda_k - \\lambda_{f_0}|), \\qquad
    c_j = \\Big(\\sum_k \\hat g_k^2 \\Phi_{jk}^2\\Big)^{1/2}, \\qquad
    C_f = \\Phi^\\top \\operatorname{diag}(a \\circ f)\\,\\Phi \\quad (K\\times K),

    S_f = \\rho\\,\\operatorname{diag}(1/c)\\,\\Phi\\,\\operatorname{diag}(\\hat g)\\,C_f
    \\quad (N\\times K), \\qquad \\rho = \\sqrt S,

    P_f(j) = \\sum_k w_k\\,S_f(j,k)^2,\\quad w_k = \\lambda_k^2 / \\textstyle\\sum_m\\lambda_m^2,
    \\qquad \\text{channel} = P_f / \\|P_f\\|_2 .

No N×N tensor is ever formed. Per (b, o) the work is two matmuls: ``C = Φᵀ [a∘f_1 ∘ Φ | …]``
(K × F·K, accumulated over vertex chunks) and, per chunk of n vertices,
``Y = Φ_chunk @ [diag(ĝ_t) C_f]_{t,f}`` (n × T·F·K); the per-vertex factor ρ/c_j is applied
afterwards in float64. Cost O(B·O·N·K²·F·(T+1)), memory bounded by the chunk size.

Shapes (batched form; every function also accepts the unbatched form without the leading B):

- ``evecs``  (B, O, N, K)  eigenvectors Φ, A-orthonormal; zero rows on padded vertices.
- ``evals``  (B, O, K)     eigenvalues λ ≥ 0, ascending.
- ``mass``   (B, N)        lumped mass a (0 on padded vertices).
- ``area``   (B,)          total area S (default ``mass.sum(-1)``).
- ``f``      (B, N, F)     input functions.
- ``taus``   (T,)          window scales τ (relative; τ·S is applied).
- ``mask``   (B, N) bool   valid vertices (optional).

Precision (spec §14.2): the window ĝ, the per-vertex norms c, the TWP weights and sums and the
channel norms are computed in float64 whatever the working dtype (that of ``evecs``), which
is used for the two large matmuls only. Each block ``diag(ĝ_t) C_f`` is divided by its largest
entry before the cast (the factor is put back in float64), so neither a window that underflows
float32 (ĝ ≈ 1e-100) nor functions of tiny or huge scale lose the float32 result.

Channel order of :func:`total_weighted_power` (and of :func:`channel_labels`) is
τ → operator → function (→ frequency k for coefficient outputs), the authors' order (spec §11).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import torch
from torch import Tensor

from torch_awft._validation import Boolean, Interval, register, validate

__all__ = [
    "DEFAULT_CHUNK_ELEMENTS",
    "awft_coefficients",
    "channel_labels",
    "heat_window",
    "modulation_matrices",
    "normalize_channels",
    "rbf_log_modulation",
    "total_weighted_power",
    "translated_windows",
    "twp_weights",
    "vertex_scales",
]

#: Default bound on the largest per-chunk temporary, counted in float64 elements: 32 MB, i.e.
#: 2²² float64 or 2²³ float32 elements. On a 2-core CPU, float32 chunks of that size (466-row
#: coefficient and 932-row modulation products) ran a B = 2 forward at 59% of the matmul peak
#: against 44% with half of it (benchmarks/RESULTS.md); twice as large fell out of the cache.
DEFAULT_CHUNK_ELEMENTS = 2**22

#: Options of the functional transforms (and of :class:`~torch_awft.nn.layer.AWFTLayer`).
TRANSFORM_CONSTRAINTS = {
    "freq0": [Interval(int, 0, None)],
    "normalize": [Boolean()],
    "chunk_size": [Interval(int, 1, None), None],
    "max_chunk_elements": [Interval(int, 1, None)],
    "checkpoint": [Boolean()],
}


# ---------------------------------------------------------------------------------------------
# Small helpers
# ---------------------------------------------------------------------------------------------


def _safe_sqrt(x: Tensor) -> tuple[Tensor, Tensor]:
    """``(sqrt(x) where x > 0 else 1, x > 0)`` with finite gradients at x = 0."""
    pos = x > 0
    return torch.sqrt(torch.where(pos, x, torch.ones_like(x))), pos


def _flush_subnormal(x: Tensor, dtype: torch.dtype) -> Tensor:
    """Cast to ``dtype`` with the values that are subnormal there set to 0.

    The window rows hold ĝ_k Φ_jk / c_j, which reach 1e-50 and below for large τ·S·λ_k; in
    float32 these become subnormal numbers, which are harmless for the result but make the
    matmul several times slower on x86 CPUs. One pass after the cast (``hardshrink`` with the
    largest subnormal as threshold zeroes exactly ``|x| < tiny``); a value just below ``tiny``
    that the cast rounds up to ``tiny`` is kept, a difference of one float32 round-off.
    """
    info = torch.finfo(dtype)
    largest_subnormal = info.tiny * (1.0 - info.eps)  # exact in double for every float dtype
    return torch.nn.functional.hardshrink(x.to(dtype), largest_subnormal)


def _default_chunk(n: int, per_vertex: int, max_elements: int) -> int:
    return int(max(1, min(n, max_elements // max(1, per_vertex))))


def _chunk_plan(
    b: int, n: int, per_vertex: int, max_elements: int, chunk_size: int | None, itemsize: int
) -> tuple[int, int]:
    """``(shapes per group, vertices per chunk)`` keeping a temporary within ``max_elements``.

    ``per_vertex`` counts the temporary's elements per vertex of one shape and ``max_elements``
    float64 elements (a working dtype of ``itemsize`` bytes may hold ``8 / itemsize`` times
    as many). Every shape gets the chunk it would get alone, so a batch runs matmuls of the
    single-shape size (and the same vertex chunks): shapes are grouped only as far as whole
    shapes fit. An explicit ``chunk_size`` keeps the whole batch together.
    """
    if chunk_size is not None:
        return b, int(chunk_size)
    bound = max(1, max_elements * 8 // itemsize)
    rows = _default_chunk(n, per_vertex, bound)
    return int(min(b, max(1, bound // max(1, per_vertex * rows)))), rows


def _valid_lengths(mask: Tensor | None, b: int, n: int) -> list[int]:
    """Per shape, one past its last valid vertex (padding sits at the end of a collated batch,
    so the chunks past it are all zero and are not computed)."""
    if mask is None:
        return [n] * b
    has = mask.any(dim=1)
    last = n - torch.flip(mask, dims=[1]).to(torch.int8).argmax(dim=1)
    return torch.where(has, last, torch.zeros_like(last)).tolist()


def _check_shapes(evecs: Tensor, evals: Tensor, mass: Tensor, f: Tensor | None) -> None:
    if evecs.ndim != 4:
        raise ValueError(f"evecs must have shape (B, O, N, K), got {tuple(evecs.shape)}")
    b, o, n, k = evecs.shape
    if tuple(evals.shape) != (b, o, k):
        raise ValueError(f"evals has shape {tuple(evals.shape)}, expected (B, O, K) = {(b, o, k)}")
    if tuple(mass.shape) != (b, n):
        raise ValueError(f"mass has shape {tuple(mass.shape)}, expected (B, N) = {(b, n)}")
    if f is not None and (f.ndim != 3 or f.shape[0] != b or f.shape[1] != n):
        raise ValueError(f"f has shape {tuple(f.shape)}, expected (B, N, F) with B={b}, N={n}")
    if not evecs.is_floating_point():
        raise TypeError(f"evecs must be a floating tensor, got {evecs.dtype}")


def _batchify(
    evecs: Tensor,
    evals: Tensor,
    mass: Tensor,
    area: Tensor | float | None,
    f: Tensor | None,
    mask: Tensor | None,
) -> tuple[bool, Tensor, Tensor, Tensor, Tensor | None, Tensor | None, Tensor | None]:
    """Add the batch axis to unbatched inputs ``evecs (O, N, K)``; report whether it did."""
    if evecs.ndim == 3:
        evecs, evals, mass = evecs[None], evals[None], mass[None]
        if area is not None:
            area = torch.as_tensor(area).reshape(1)
        if f is not None:
            if f.ndim == 1:
                f = f[:, None]
            f = f[None]
        if mask is not None:
            mask = mask[None]
        squeeze = True
    else:
        squeeze = False
        if area is not None:
            area = torch.as_tensor(area)
            if area.ndim == 0:
                area = area.reshape(1).expand(evecs.shape[0])
    return squeeze, evecs, evals, mass, area, f, mask  # type: ignore[return-value]


def _area64(mass: Tensor, area: Tensor | None) -> Tensor:
    if area is None:
        return mass.to(torch.float64).sum(-1)
    return torch.as_tensor(area, device=mass.device).to(torch.float64)


# ---------------------------------------------------------------------------------------------
# Window
# ---------------------------------------------------------------------------------------------


def heat_window(
    evals: Tensor,
    area: Tensor,
    taus: Tensor,
    freq0: int = 0,
    log_modulation: Tensor | None = None,
) -> Tensor:
    """Spectral window ĝ of spec §10 step 1 / §11, in float64.

    Parameters
    ----------
    evals : Tensor of shape (B, O, K)
        Eigenvalues λ of each operator (the window uses the operator's own eigenvalues).
    area : Tensor of shape (B,)
        Total area S (τ^abs = τ·S, all operators share the mass matrix).
    taus : Tensor of shape (T,)
        Relative window scales τ.
    freq0 : int
        0-based index of the centre frequency λ_{f0} (the authors' ``freqs0 = 1`` is 0 here).
    log_modulation : Tensor broadcastable to (B, O, T, K), optional
        Added to the exponent: ĝ = exp(−τ S |λ − λ_{f0}| + log_modulation) (learnable windows).

    Returns
    -------
    Tensor of shape (B, O, T, K), float64
        ``exp(-taus[t] * area[b] * |evals[b, o, :] - evals[b, o, freq0]|)``.
    """
    lam = evals.to(torch.float64)
    k = lam.shape[-1]
    if not -k <= freq0 < k:
        raise ValueError(f"freq0={freq0} out of range for K={k} eigenpairs")
    dlam = (lam - lam[..., freq0 : freq0 + 1]).abs()  # (B, O, K)
    tau_abs = taus.to(torch.float64)[None, :] * area.to(torch.float64)[:, None]  # (B, T)
    expo = -tau_abs[:, None, :, None] * dlam[:, :, None, :]  # (B, O, T, K)
    if log_modulation is not None:
        expo = expo + log_modulation.to(torch.float64)
    return torch.exp(expo)


def rbf_log_modulation(
    evals: Tensor,
    area: Tensor,
    weights: Tensor,
    freq0: int = 0,
    width: float | None = None,
) -> Tensor:
    """Log-domain modulation of a learnable window: a sum of Gaussian bumps in eigenvalue.

    ``log_mod[b,o,t,k] = Σ_j weights[t,j] · exp(−(x_k − μ_j)² / (2σ²))`` with the
    Weyl-normalised eigenvalue ``x_k = S·|λ_k − λ_{f0}| / (4π K)`` (≈ k/K on any surface, so the
    same weights mean the same thing on shapes of any size), centres ``μ_j = j/(J−1)`` on [0, 1]
    and width ``σ = 1/(J−1)`` (or ``width``). ``weights = 0`` gives the plain heat window.

    Parameters
    ----------
    evals : Tensor of shape (B, O, K)
    area : Tensor of shape (B,)
    weights : Tensor of shape (T, J)
        One row of J bump weights per window scale.

    Returns
    -------
    Tensor of shape (B, O, T, K), float64
    """
    lam = evals.to(torch.float64)
    k = lam.shape[-1]
    j = weights.shape[-1]
    x = area.to(torch.float64)[:, None, None] * (lam - lam[..., freq0 : freq0 + 1]).abs()
    x = x / (4.0 * math.pi * k)  # (B, O, K)
    mu = torch.linspace(0.0, 1.0, j, dtype=torch.float64, device=lam.device)
    sigma = width if width is not None else 1.0 / max(1, j - 1)
    basis = torch.exp(-((x[..., None] - mu) ** 2) / (2.0 * sigma**2))  # (B, O, K, J)
    w = weights.to(torch.float64)
    return torch.einsum("bokj,tj->botk", basis, w)


def twp_weights(evals: Tensor) -> Tensor:
    """TWP weights ``w_k = λ_k² / Σ_m λ_m²`` over the given K pairs, float64, (..., K)."""
    lam2 = evals.to(torch.float64) ** 2
    tot = lam2.sum(-1, keepdim=True)
    return lam2 / torch.where(tot > 0, tot, torch.ones_like(tot))


# ---------------------------------------------------------------------------------------------
# The two products
# ---------------------------------------------------------------------------------------------


def modulation_matrices(
    evecs: Tensor,
    mass: Tensor,
    f: Tensor,
    chunk_size: int | None = None,
    max_chunk_elements: int = DEFAULT_CHUNK_ELEMENTS,
    flat: bool = False,
) -> Tensor:
    """``C_f = Φᵀ diag(a ∘ f) Φ`` for every operator and function, accumulated over vertex chunks.

    Parameters
    ----------
    evecs : Tensor of shape (B, O, N, K)
    mass : Tensor of shape (B, N)
    f : Tensor of shape (B, N, F)
    chunk_size : int, optional
        Vertices per chunk (default: bounded by ``max_chunk_elements`` for the (B,O,n,F,K)
        temporary).
    max_chunk_elements : int
        Bound on that temporary, in float64 elements (8 bytes; twice as many in float32).
    flat : bool
        Return the layout (B, O, K, F·K) with ``[k, f*K + l] = C_f[k, l]`` (used internally).

    Returns
    -------
    Tensor of shape (B, O, F, K, K), dtype of ``evecs`` (symmetric in the last two axes)
    """
    b, o, n, k = evecs.shape
    nf = f.shape[-1]
    af = mass.to(evecs.dtype)[..., None] * f.to(evecs.dtype)  # (B, N, F)
    group, rows = _chunk_plan(b, n, o * nf * k, max_chunk_elements, chunk_size,
                              evecs.element_size())
    groups = []
    for b0 in range(0, b, group):
        phis, afs = evecs[b0 : b0 + group], af[b0 : b0 + group]
        g = phis.shape[0]
        acc = evecs.new_zeros(g, o, k, nf * k)
        for s in range(0, n, rows):
            phi = phis[:, :, s : s + rows]  # (g, O, n, K)
            x = phi[:, :, :, None, :] * afs[:, None, s : s + rows, :, None]  # (g, O, n, F, K)
            # accumulated in place: no fresh (g, O, K, F·K) sum per chunk
            acc.add_(phi.transpose(-1, -2) @ x.reshape(g, o, phi.shape[2], nf * k))
        groups.append(acc)
    acc = torch.cat(groups) if len(groups) > 1 else groups[0]  # (B, O, K, F*K)
    if flat:
        return acc
    return acc.reshape(b, o, k, nf, k).permute(0, 1, 3, 2, 4)


def translated_windows(evecs: Tensor, window: Tensor, rho: Tensor | None = None) -> Tensor:
    """Rows of the normalised translated windows ``ρ · diag(1/c) Φ diag(ĝ)``, in float64.

    Row j is the spectral representation of the window translated to vertex j, divided by its
    A-norm ``c_j = (Σ_k ĝ_k² Φ_jk²)^{1/2}``. Rows with ``c_j = 0`` (padded vertices) are 0.

    Parameters
    ----------
    evecs : Tensor of shape (B, O, n, K)
    window : Tensor of shape (B, O, T, K)
    rho : Tensor of shape (B,), optional
        Global factor ρ = √S (omitted when None).

    Returns
    -------
    Tensor of shape (B, O, T, n, K), float64
    """
    g = evecs.to(torch.float64)[:, :, None, :, :] * window.to(torch.float64)[:, :, :, None, :]
    c, pos = _safe_sqrt((g * g).sum(-1, keepdim=True))  # (B, O, T, n, 1)
    scale = torch.where(pos, 1.0 / c, torch.zeros_like(c))
    if rho is not None:
        scale = scale * rho.to(torch.float64)[:, None, None, None, None]
    return g * scale


def vertex_scales(evecs: Tensor, window: Tensor, rho: Tensor | None = None,
                  window_norm: bool = True) -> Tensor:
    """``ρ / c_j`` with ``c_j = (Σ_k ĝ_k² Φ_jk²)^{1/2}`` (0 where c_j = 0), in float64.

    Parameters
    ----------
    evecs : Tensor of shape (B, O, n, K)
    window : Tensor of shape (B, O, T, K)
    rho : Tensor of shape (B,), optional
    window_norm : divide by ``c_j`` (the authors' code, spec §10 step 3); ``False`` gives
        the paper's Eq. (10), ``ρ`` alone (still 0 where ``c_j = 0``, i.e. padded vertices)

    Returns
    -------
    Tensor of shape (B, O, n, T), float64
    """
    phi2 = evecs.to(torch.float64).square()
    c2 = phi2 @ window.to(torch.float64).square().transpose(-1, -2)  # (B, O, n, T)
    c, pos = _safe_sqrt(c2)
    num = torch.ones_like(c) if rho is None else rho.to(torch.float64)[:, None, None, None]
    if not window_norm:
        return torch.where(pos, num.expand_as(c), torch.zeros_like(c))
    return torch.where(pos, num / c, torch.zeros_like(c))


def _windowed_rhs(cflat: Tensor, window: Tensor) -> tuple[Tensor, Tensor]:
    """``diag(ĝ_t) C_f / m_{t,f}`` for all (t, f), and the block maxima ``m``.

    Returns ``rhs`` of shape (B, O, K, T·F·K) in the working dtype and ``m`` of shape
    (B, O, T, F) in float64 (detached: it is divided out here and multiplied back in float64,
    so the value is exact and needs no gradient). The rescaling keeps the float32 products and
    squares far from underflow whatever the scale of f (spec §14.2). Built in float64 and cast
    with subnormals flushed (``ĝ`` reaches 1e-50 and below, and subnormal operands make float32
    matmuls several times slower on x86 CPUs).
    """
    b, o, k, fk = cflat.shape
    t = window.shape[2]
    nf = fk // k
    c64 = cflat.to(torch.float64)
    w64 = window.to(torch.float64)
    # m = max_{k,l} |ĝ_k C_kl| = max_k |ĝ_k| max_l |C_kl| exactly (rounding is monotone), from
    # the (B, O, K, F) row maxima instead of a pass over the T-times larger product
    row_max = c64.detach().abs().reshape(b, o, k, nf, k).amax(-1)  # (B, O, K, F)
    m = (w64.detach().abs()[..., None] * row_max[:, :, None]).amax(3)  # (B, O, T, F)
    m = torch.where(m > 0, m, torch.ones_like(m))
    rhs = w64.transpose(-1, -2)[..., None] * c64[:, :, :, None, :]  # (B, O, K, T, F*K)
    rhs = rhs.reshape(b, o, k, t, nf, k) / m[:, :, None, :, :, None]
    return _flush_subnormal(rhs, cflat.dtype).reshape(b, o, k, t * fk), m


def _coefficient_blocks(
    evecs: Tensor,
    window: Tensor,
    rho: Tensor,
    cflat: Tensor,
    fn: Callable[[Tensor, Tensor], Tensor],
    *,
    vertex_dim: int,
    mask: Tensor | None,
    chunk_size: int | None,
    max_chunk_elements: int,
    checkpoint: bool,
    window_norm: bool = True,
) -> Tensor:
    """``fn(y, scale)`` over vertex chunks (and batch groups), concatenated.

    ``y = Φ diag(ĝ) C / m`` of shape (g, O, n, T, F, K) in the working dtype (one matmul with a
    K × T·F·K right-hand side) and ``scale = m ρ / c`` of shape (g, O, n, T, F) in float64, so
    that the coefficients are ``S = scale[..., None] * y``. ``fn`` returns a tensor with the
    batch on axis 0 and the vertices on ``vertex_dim``; chunks past a shape's last valid vertex
    are zero and are filled in without being computed.
    """
    b, o, n, k = evecs.shape
    t = window.shape[2]
    nf = cflat.shape[-1] // k
    group, rows = _chunk_plan(b, n, o * t * nf * k, max_chunk_elements, chunk_size,
                              evecs.element_size())
    valid = _valid_lengths(mask, b, n)

    def one(phi: Tensor, window: Tensor, rho: Tensor, rhs: Tensor, m: Tensor) -> Tensor:
        y = (phi @ rhs).reshape(phi.shape[0], o, phi.shape[2], t, nf, k)
        scale = vertex_scales(phi, window, rho, window_norm)[..., None] * m[:, :, None]
        return fn(y, scale)

    out = []
    for b0 in range(0, b, group):
        sl = slice(b0, b0 + group)
        # one group's right-hand side at a time: its float64 temporaries stay cache-sized
        rhs, m = _windowed_rhs(cflat[sl], window[sl])
        args = (window[sl], rho[sl], rhs, m)
        end = max(valid[sl])
        parts = []
        for s0 in range(0, end, rows):
            phi = evecs[sl, :, s0 : min(s0 + rows, end)]
            if checkpoint and torch.is_grad_enabled():
                from torch.utils.checkpoint import checkpoint as _ckpt

                parts.append(_ckpt(one, phi, *args, use_reentrant=False))
            else:
                parts.append(one(phi, *args))
        if end < n or not parts:
            like = parts[0] if parts else fn(*_empty_chunk(evecs[sl], t, nf))
            shape = list(like.shape)
            shape[vertex_dim] = n - end
            parts.append(like.new_zeros(shape))
        out.append(torch.cat(parts, dim=vertex_dim) if len(parts) > 1 else parts[0])
    return torch.cat(out) if len(out) > 1 else out[0]


def _empty_chunk(evecs: Tensor, t: int, nf: int) -> tuple[Tensor, Tensor]:
    """A zero-vertex ``(y, scale)`` pair, to learn the shape and dtype ``fn`` returns."""
    g, o, _, k = evecs.shape
    y = evecs.new_zeros(g, o, 0, t, nf, k)
    return y, y.new_zeros(g, o, 0, t, nf, dtype=torch.float64)


def _prepare(
    evecs: Tensor,
    evals: Tensor,
    mass: Tensor,
    f: Tensor,
    taus: Tensor | Sequence[float] | None,
    area: Tensor | float | None,
    mask: Tensor | None,
    freq0: int,
    window: Tensor | None,
) -> tuple[bool, Tensor, Tensor, Tensor, Tensor, Tensor, Tensor | None, Tensor]:
    squeeze, evecs, evals, mass, area, f, mask = _batchify(evecs, evals, mass, area, f, mask)
    _check_shapes(evecs, evals, mass, f)
    if mask is not None:
        if tuple(mask.shape) != tuple(mass.shape):
            raise ValueError(f"mask has shape {tuple(mask.shape)}, expected {tuple(mass.shape)}")
        mask = mask.to(torch.bool)
        mass = mass * mask.to(mass.dtype)  # masked vertices drop out of C_f and of S
    area64 = _area64(mass, area)  # (B,)
    if window is None:
        if taus is None:
            raise ValueError("give either taus or a precomputed window")
        taus_t = torch.as_tensor(taus, dtype=torch.float64, device=evecs.device).reshape(-1)
        window = heat_window(evals, area64, taus_t, freq0)
    else:
        b, o, _, k = evecs.shape
        if window.ndim != 4 or window.shape[0] != b or window.shape[1] != o or window.shape[3] != k:
            raise ValueError(
                f"window has shape {tuple(window.shape)}, expected (B, O, T, K) with "
                f"B={b}, O={o}, K={k}"
            )
    return squeeze, evecs, evals, mass, f, window, mask, area64


def awft_coefficients(
    evecs: Tensor,
    evals: Tensor,
    mass: Tensor,
    f: Tensor,
    taus: Tensor | Sequence[float] | None = None,
    area: Tensor | float | None = None,
    *,
    mask: Tensor | None = None,
    freq0: int = 0,
    window: Tensor | None = None,
    chunk_size: int | None = None,
    max_chunk_elements: int = DEFAULT_CHUNK_ELEMENTS,
    checkpoint: bool = False,
    window_norm: bool = True,
) -> Tensor:
    """Windowed Fourier coefficients ``S[b,o,t,f,j,k] = ρ ⟨f φ_k, g_{t,j}⟩_A`` (spec §10 step 4).

    Parameters
    ----------
    evecs : Tensor of shape (B, O, N, K)
    evals : Tensor of shape (B, O, K)
    mass : Tensor of shape (B, N)
    f : Tensor of shape (B, N, F)
    taus : Tensor or sequence of shape (T,)
        Window scales (ignored when ``window`` is given).
    area : Tensor of shape (B,) or float, optional
        Total area S (default ``mass.sum(-1)`` over valid vertices).
    mask : Tensor of shape (B, N), bool, optional
        Valid vertices; the others get zero mass (they drop out of C_f) and zero output.
    freq0 : int
        0-based centre frequency of the window (default 0 = λ₁ ≈ 0, the authors' setting).
    window : Tensor of shape (B, O, T, K), optional
        A precomputed window ĝ (e.g. a learnable one); overrides ``taus``.
    chunk_size : int, optional
        Vertices per chunk (default from ``max_chunk_elements``).
    max_chunk_elements : int
        Bound on each chunk's largest temporary, in float64 elements (8 bytes: a float32
        temporary holds twice as many); each shape of a batch gets the chunk it would get alone.
    checkpoint : bool
        Recompute each chunk in the backward pass instead of storing it (bounded memory when
        differentiating).
    window_norm : bool
        Divide every translated window by its norm ``c_j`` (default, the authors' code);
        ``False`` is the paper's formula, Eqs. (10)–(12), without that normalisation
        (spec §12 item 6).

    Returns
    -------
    Tensor of shape (B, O, T, F, N, K), dtype of ``evecs`` (no leading B for unbatched input)
    """
    validate({"freq0": freq0, "chunk_size": chunk_size, "max_chunk_elements": max_chunk_elements,
              "checkpoint": checkpoint}, TRANSFORM_CONSTRAINTS, "awft_coefficients")
    squeeze, evecs, evals, mass, f, window, mask, area64 = _prepare(
        evecs, evals, mass, f, taus, area, mask, freq0, window
    )
    cflat = modulation_matrices(evecs, mass, f, chunk_size, max_chunk_elements, flat=True)
    rho = torch.sqrt(area64)

    def scale(y: Tensor, sc: Tensor) -> Tensor:  # -> (g, O, T, F, n, K)
        s = y * sc.to(y.dtype)[..., None]
        return s.permute(0, 1, 3, 4, 2, 5)

    s = _coefficient_blocks(evecs, window, rho, cflat, scale, vertex_dim=4, mask=mask,
                            chunk_size=chunk_size, max_chunk_elements=max_chunk_elements,
                            checkpoint=checkpoint, window_norm=window_norm)
    if mask is not None:
        s = s * mask[:, None, None, None, :, None].to(s.dtype)
    return s[0] if squeeze else s


def normalize_channels(x: Tensor, mask: Tensor | None = None, dim: int = -2) -> Tensor:
    """Divide every channel by its Euclidean norm over vertices, accumulated in float64.

    Parameters
    ----------
    x : Tensor, e.g. of shape (B, N, C)
        Values; any floating dtype (the result keeps it unless x is float64 already).
    mask : Tensor of shape (B, N), bool, optional
        Valid vertices; masked-out entries are set to 0 and excluded from the norm.
    dim : int
        The vertex axis.

    Returns
    -------
    Tensor like ``x``
        Channels of zero norm stay 0 (no division by zero, finite gradients).
    """
    x64 = x.to(torch.float64)
    if mask is not None:
        shape = [1] * x.ndim
        dim_ = dim % x.ndim
        shape[0], shape[dim_] = mask.shape[0], mask.shape[1]
        x64 = x64 * mask.reshape(shape).to(torch.float64)
    nrm, pos = _safe_sqrt((x64 * x64).sum(dim, keepdim=True))
    return torch.where(pos, x64 / nrm, torch.zeros_like(x64)).to(x.dtype)


def total_weighted_power(
    evecs: Tensor,
    evals: Tensor,
    mass: Tensor,
    f: Tensor,
    taus: Tensor | Sequence[float] | None = None,
    area: Tensor | float | None = None,
    *,
    mask: Tensor | None = None,
    freq0: int = 0,
    window: Tensor | None = None,
    normalize: bool = True,
    chunk_size: int | None = None,
    max_chunk_elements: int = DEFAULT_CHUNK_ELEMENTS,
    checkpoint: bool = False,
    window_norm: bool = True,
    operator_order: Sequence[int] | None = None,
) -> Tensor:
    """AWFT descriptor: total weighted power of the windowed Fourier coefficients (spec §10–§11).

    ``P[b, j, (t, o, f)] = Σ_k w_k S[b,o,t,f,j,k]²`` with ``w = λ²/‖λ‖²`` of operator o,
    optionally divided by its Euclidean norm over the (valid) vertices. The coefficients are
    never materialised as a whole: each vertex chunk is reduced over k at once.

    Parameters
    ----------
    Same as :func:`awft_coefficients`, plus

    normalize : bool
        Divide each channel by its L2 norm over vertices (the authors' final step, spec §10.6),
        accumulated in float64; zero channels stay zero.
    window_norm : bool
        As in :func:`awft_coefficients` (``False``: the paper's Eq. 10–12).
    operator_order : sequence of int, optional
        The output's operators as indices into the O axis of ``evecs`` (O' of them, repeats
        allowed; default ``0 .. O−1``), applied before the normalisation. Lets a caller keep
        the operators in their stored order (no copy of the eigenvectors) and still get the
        channels, bit for bit, as if ``evecs`` had been given in that order.

    Returns
    -------
    Tensor of shape (B, N, C), C = T·O'·F, dtype of ``evecs``
        Channel ``c = (t·O' + o)·F + f`` (τ → operator → function). Padded / masked-out
        vertices are 0. Unbatched input gives (N, C).
    """
    validate({"freq0": freq0, "chunk_size": chunk_size, "max_chunk_elements": max_chunk_elements,
              "checkpoint": checkpoint, "normalize": normalize}, TRANSFORM_CONSTRAINTS,
             "total_weighted_power")
    squeeze, evecs, evals, mass, f, window, mask, area64 = _prepare(
        evecs, evals, mass, f, taus, area, mask, freq0, window
    )
    b, o, n, k = evecs.shape
    t, nf = window.shape[2], f.shape[-1]
    cflat = modulation_matrices(evecs, mass, f, chunk_size, max_chunk_elements, flat=True)
    # fold √w into the right-hand side: Σ_k w_k (G C)_k² = Σ_k ((G C) diag(√w))_k²
    sqrt_w = torch.sqrt(twp_weights(evals)).to(evecs.dtype)  # (B, O, K)
    cflat = (cflat.reshape(b, o, k, nf, k) * sqrt_w[:, :, None, None, :]).reshape(b, o, k, nf * k)
    rho = torch.sqrt(area64)

    def reduce(y: Tensor, sc: Tensor) -> Tensor:  # -> (g, n, T, O, F), float64
        # Σ_k S_k² = (m ρ/c)² ‖y‖²: y is O(|Φ|) by construction, so its squares do not
        # underflow in float32; the tiny/huge factors stay in float64. The norm's backward is
        # 0 at a zero row (padded vertices).
        r = torch.linalg.vector_norm(y, dim=-1).to(torch.float64) * sc
        return (r * r).permute(0, 2, 3, 1, 4)

    p = _coefficient_blocks(evecs, window, rho, cflat, reduce, vertex_dim=1, mask=mask,
                            chunk_size=chunk_size, max_chunk_elements=max_chunk_elements,
                            checkpoint=checkpoint, window_norm=window_norm)
    if operator_order is not None:
        order = [int(i) for i in operator_order]
        if not order or min(order) < 0 or max(order) >= o:
            raise ValueError(f"operator_order must index the {o} operators, got {order}")
        p = p.index_select(3, torch.as_tensor(order, device=p.device))
        o = len(order)
    p = p.reshape(b, n, t * o * nf)
    if mask is not None:
        p = p * mask[:, :, None].to(p.dtype)
    if normalize:
        p = normalize_channels(p, mask, dim=1)
    p = p.to(evecs.dtype)
    return p[0] if squeeze else p


# ---------------------------------------------------------------------------------------------
# Channel labels
# ---------------------------------------------------------------------------------------------


def channel_labels(
    taus: Sequence[float] | Tensor,
    configs: Sequence[Any],
    function_names: Sequence[str] | int,
    n_freq: int | None = None,
    freq0: int = 0,
) -> list[dict[str, Any]]:
    """One dict per output channel, in output order τ → operator → function (→ k).

    Parameters
    ----------
    taus : sequence of float, length T
    configs : sequence of OperatorConfig or (alpha, theta) pairs, length O (θ in radians)
    function_names : sequence of str, length F, or an int F (names ``"f0"``, ``"f1"``, ...)
    n_freq : int, optional
        For coefficient outputs: K' frequencies per (τ, operator, function); adds key ``k``.

    Returns
    -------
    list of dict
        Keys ``index, tau, alpha, theta, theta_deg, isotropic, function, freq0, name``
        (and ``k``).
    """
    if isinstance(function_names, int):
        function_names = [f"f{i}" for i in range(function_names)]
    taus_l = [float(x) for x in torch.as_tensor(taus, dtype=torch.float64).reshape(-1).tolist()]
    out: list[dict[str, Any]] = []
    ks: list[int | None] = list(range(n_freq)) if n_freq is not None else [None]
    for tau in taus_l:
        for cfg in configs:
            alpha, theta = float(cfg[0]), float(cfg[1])
            iso = alpha == 0.0
            op = "iso" if iso else f"a{alpha:g}_t{math.degrees(theta):g}"
            for fname in function_names:
                for kk in ks:
                    d: dict[str, Any] = {
                        "index": len(out),
                        "tau": tau,
                        "alpha": alpha,
                        "theta": theta,
                        "theta_deg": math.degrees(theta),
                        "isotropic": iso,
                        "function": str(fname),
                        "freq0": freq0,
                    }
                    name = f"tau{tau:g}/{op}/{fname}"
                    if kk is not None:
                        d["k"] = kk
                        name += f"/k{kk}"
                    d["name"] = name
                    out.append(d)
    return out


def _tiny_transform(name: str, value: Any) -> Tensor:
    """total_weighted_power on a 4-vertex, 3-eigenpair input with one option set."""
    evecs, evals = torch.eye(4, 3, dtype=torch.float64), torch.tensor([0.0, 1.0, 2.0])
    return total_weighted_power(evecs[None], evals[None], torch.ones(4), torch.ones(4, 1),
                                taus=[0.1], **{name: value})


register("total_weighted_power", TRANSFORM_CONSTRAINTS, _tiny_transform)
