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
(K × F·K, accumulated over vertex chunks; only its upper triangle, C_f being symmetric)
and, per chunk of n vertices, ``Y = Φ_chunk @ [diag(ĝ_t) C_f]_{t,f}`` (n × T·F·K); the
per-vertex factor ρ/c_j is applied afterwards in float64. Cost O(B·O·N·K²·F·(T+1)), memory
bounded by the chunk size.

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

The window and its derived quantities (:func:`heat_window`, :func:`rbf_log_modulation`,
:func:`translated_windows`, :func:`vertex_scales`, :func:`twp_weights`) live in
:mod:`torch_awft.nn.windows` and the vertex-chunked evaluation in :mod:`torch_awft.nn._chunks`;
this module is the one import path of all the transform's public names.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from typing import Any

import torch
from torch import Tensor

from torch_awft._validation import Boolean, Interval, register, validate
from torch_awft.geometry.bases import operator_label
from torch_awft.nn._chunks import _chunk_plan, _coefficient_blocks
from torch_awft.nn.windows import (
    _safe_sqrt,
    heat_window,
    rbf_log_modulation,
    translated_windows,
    twp_weights,
    vertex_scales,
)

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
# The two products and the descriptor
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

    Each ``C_f`` is symmetric, so only its upper triangle is computed: the rows are split into
    :data:`_SYMMETRIC_ROW_BLOCKS` blocks and block ``[r, r')`` is multiplied with the columns
    ``l ≥ r`` only (3/4 of the full product's work with 2 blocks); the result is the upper
    triangle mirrored, exactly symmetric (the full product is symmetric only up to rounding:
    the entries below the diagonal differ from it by an ulp or so).

    Parameters
    ----------
    evecs : Tensor of shape (B, O, N, K)
    mass : Tensor of shape (B, N)
    f : Tensor of shape (B, N, F)
    chunk_size : int, optional
        Vertices per chunk (default: bounded by ``max_chunk_elements`` for the (B,O,n,K,F)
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
    spans = _row_blocks(k)
    reuse = not (torch.is_grad_enabled() and (evecs.requires_grad or af.requires_grad))
    groups = []
    for b0 in range(0, b, group):
        phis, afs = evecs[b0 : b0 + group], af[b0 : b0 + group]
        g = phis.shape[0]
        # acc[i]: rows spans[i] of every C_f, columns l >= spans[i][0], in the (l, f) layout
        # of x below: a column range of x is then a strided view, not a copy
        acc = [evecs.new_zeros(g, o, r1 - r0, (k - r0) * nf) for r0, r1 in spans]
        x_buf = evecs.new_empty(g * o * rows * k * nf) if reuse else None
        for s in range(0, n, rows):
            phi = phis[:, :, s : s + rows]  # (g, O, n, K)
            m = phi.shape[2]
            left, right = phi[:, :, :, :, None], afs[:, None, s : s + rows, None, :]
            if x_buf is None:
                x = left * right  # (g, O, n, K, F)
            else:  # no fresh 32 MB temporary per chunk (its page faults cost ~10 % here)
                x = torch.mul(left, right, out=x_buf[: g * o * m * k * nf].view(g, o, m, k, nf))
            x = x.view(g, o, m, k * nf)
            for a, (r0, r1) in zip(acc, spans, strict=True):
                a.add_(phi[..., r0:r1].transpose(-1, -2) @ x[..., r0 * nf :])
        groups.append(_mirror_upper(acc, spans, nf))
    c = torch.cat(groups) if len(groups) > 1 else groups[0]  # (B, O, K, K, F): [k, l, f]
    if flat:
        return c.permute(0, 1, 2, 4, 3).reshape(b, o, k, nf * k)
    return c.permute(0, 1, 4, 2, 3)


#: Row blocks of the upper-triangle product in :func:`modulation_matrices`: with b blocks the
#: work is (b + 1) / (2 b) of the full product. 2 is the fastest at K = 200 on the 2-core CPU
#: here (0.79 of the full product's CPU time; 3 blocks 0.91, 4 blocks 0.94: thinner matmuls).
_SYMMETRIC_ROW_BLOCKS = 2


def _row_blocks(k: int) -> list[tuple[int, int]]:
    """The row ranges ``[r0, r1)`` of :data:`_SYMMETRIC_ROW_BLOCKS` near-equal blocks of ``k``."""
    nb = max(1, min(_SYMMETRIC_ROW_BLOCKS, k))
    starts = [round(i * k / nb) for i in range(nb + 1)]
    return list(itertools.pairwise(starts))


def _mirror_upper(acc: list[Tensor], spans: list[tuple[int, int]], nf: int) -> Tensor:
    """The symmetric ``(g, O, K, K, F)`` matrices ``[k, l, f]`` from their row blocks.

    ``acc[i]`` holds the rows ``spans[i]`` and the columns ``l ≥ spans[i][0]`` in the
    ``(l, f)`` layout; the entries with ``l ≥ k`` are kept and mirrored below the diagonal.
    """
    g, o = acc[0].shape[:2]
    k = spans[-1][1]
    full = acc[0].new_zeros(g, o, k, k, nf)
    for a, (r0, r1) in zip(acc, spans, strict=True):
        full[:, :, r0:r1, r0:] = a.view(g, o, r1 - r0, k - r0, nf)
    idx = torch.arange(k, device=full.device)
    upper = (idx[None, :] >= idx[:, None])[:, :, None]  # (K, K, 1): l >= k
    return torch.where(upper, full, full.transpose(2, 3))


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
        (and ``k``); ``name`` is ``tau<τ>/<operator label>/<function>[/k<k>]`` with the
        label of :func:`~torch_awft.geometry.bases.operator_label`.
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
            op = operator_label(alpha, theta)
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
