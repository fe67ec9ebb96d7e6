"""Vertex-chunked evaluation of the windowed products (private to :mod:`torch_awft.nn.transform`).

Layer nn (torch). The chunk plan bounds every temporary by ``max_chunk_elements``; the
coefficient blocks ``Φ diag(ĝ) C / m`` are evaluated chunk by chunk (and batch group by batch
group) and handed to a reduction, so that no (B, O, T, F, N, K) tensor is ever formed unless
the caller asks for the coefficients themselves.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import Tensor

from torch_awft.nn.windows import vertex_scales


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
    are zero and are filled in without being computed. Without autograd the products of all
    chunks share one buffer, so ``fn`` must return a new tensor, not a view of ``y``.
    """
    b, o, n, k = evecs.shape
    t = window.shape[2]
    nf = cflat.shape[-1] // k
    group, rows = _chunk_plan(b, n, o * t * nf * k, max_chunk_elements, chunk_size,
                              evecs.element_size())
    valid = _valid_lengths(mask, b, n)

    def one(phi: Tensor, window: Tensor, rho: Tensor, rhs: Tensor, m: Tensor,
            y_buf: Tensor | None = None) -> Tensor:
        g, _, rows_here, _ = phi.shape
        if y_buf is None:
            y = phi @ rhs
        else:  # into one reused buffer: no fresh 32 MB temporary (and its page faults) per chunk
            y_out = y_buf[: g * o * rows_here * t * nf * k].view(g, o, rows_here, t * nf * k)
            y = torch.matmul(phi, rhs, out=y_out)
        y = y.reshape(g, o, rows_here, t, nf, k)
        scale = vertex_scales(phi, window, rho, window_norm)[..., None] * m[:, :, None]
        return fn(y, scale)

    out = []
    for b0 in range(0, b, group):
        sl = slice(b0, b0 + group)
        # one group's right-hand side at a time: its float64 temporaries stay cache-sized
        rhs, m = _windowed_rhs(cflat[sl], window[sl])
        args = (window[sl], rho[sl], rhs, m)
        end = max(valid[sl])
        y_buf = None
        if not (torch.is_grad_enabled() and any(x.requires_grad for x in (evecs, rhs, m))):
            g = evecs[sl].shape[0]
            y_buf = evecs.new_empty(g * o * min(rows, max(end, 1)) * t * nf * k)
        parts = []
        for s0 in range(0, end, rows):
            phi = evecs[sl, :, s0 : min(s0 + rows, end)]
            if checkpoint and torch.is_grad_enabled():
                from torch.utils.checkpoint import checkpoint as _ckpt

                parts.append(_ckpt(one, phi, *args, use_reentrant=False))
            else:
                parts.append(one(phi, *args, y_buf))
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

