"""The AWFT as a torch module.

Layer 4 (torch). :class:`AWFTLayer` wraps the pure functions of :mod:`torch_awft.nn.transform`;
it reads one shape's :class:`~torch_awft.geometry.bases.SpectralBases` or a padded
:class:`~torch_awft.nn.batching.BatchedBases` of several (:func:`collate_bases`, defined with
the other batching helpers in :mod:`torch_awft.nn.batching` and importable from here too).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
from torch import Tensor, nn

from torch_awft._validation import Boolean, Interval, ListOf, Options, invalid, register, validate
from torch_awft.geometry.bases import OperatorConfig, SpectralBases, canonical_config
from torch_awft.nn.batching import (
    BatchedBases,
    OperatorLike,
    _canon,
    _find_operators,
    _unique,
    bases_tensors,
    collate_bases,
    collate_functions,
    split_batch,
)
from torch_awft.nn.transform import (
    DEFAULT_CHUNK_ELEMENTS,
    TRANSFORM_CONSTRAINTS,
    awft_coefficients,
    channel_labels,
    heat_window,
    normalize_channels,
    rbf_log_modulation,
    total_weighted_power,
)

__all__ = ["AWFTLayer", "BatchedBases", "collate_bases", "collate_functions", "split_batch"]

_OUTPUTS = ("twp", "coeffs", "abs", "squared")
_WINDOWS = ("heat", "rbf")

#: Options of :class:`AWFTLayer` (the functional transform's plus the layer's own).
LAYER_CONSTRAINTS = {
    **TRANSFORM_CONSTRAINTS,
    "taus": [ListOf(Interval(float, 0, None, closed="neither"), min_len=1),
             Interval(float, 0, None, closed="neither")],
    "n_eig": [Interval(int, 1, None), None],
    "output": [Options(_OUTPUTS)],
    "window": [Options(_WINDOWS)],
    "learn_tau": [Boolean()],
    "n_window_params": [Interval(int, 1, None)],
}


# ---------------------------------------------------------------------------------------------
# The layer
# ---------------------------------------------------------------------------------------------


class AWFTLayer(nn.Module):
    r"""Anisotropic Windowed Fourier Transform descriptor (Melzi et al. 2016; spec §10–§11).

    For each window scale τ, operator o = (α, θ) and input function f:

    .. math::

        S_f = \rho\,\mathrm{diag}(1/c)\,\Phi\,\mathrm{diag}(\hat g)\,\Phi^\top
              \mathrm{diag}(a\circ f)\,\Phi,\qquad
        \hat g_k = e^{-\tau S|\lambda_k-\lambda_{f_0}|}\,m_k,\qquad
        P_f = \textstyle\sum_k \frac{\lambda_k^2}{\|\lambda\|^2} S_{f,k}^2,

    with ``c_j`` the norm of the window translated to vertex j, ρ = √S and ``m_k = 1`` (heat
    window) or ``m_k = exp(Σ_j β_{τ,j} RBF_j(x_k))`` (``window="rbf"``, β learnable, initialised
    to 0; see :func:`torch_awft.nn.transform.rbf_log_modulation`). The untrained layer with
    ``output="twp"`` and ``normalize=True`` is the authors' descriptor.

    Parameters
    ----------
    taus : sequence of float, default (0.002, 0.05)
        Window scales τ (relative to the area, τ^abs = τ·S). The authors' AWFT demo values.
    n_eig : int, optional
        K' ≤ K eigenpairs to use for window, modulation and TWP (default: all of the bases).
    output : {"twp", "coeffs", "abs", "squared"}, default "twp"
        "twp": total weighted power, C = T·O·F channels. "coeffs": the coefficients S,
        "abs": |S|, "squared": S²; then C = T·O·F·K'.
    normalize : bool, default True
        Divide each output channel by its L2 norm over the valid vertices (float64
        accumulation; a zero channel stays 0).
    operators : sequence of OperatorConfig or (alpha, theta), optional
        Operators to use, in output order (θ in radians; repeats allowed). Default: every
        operator of the bases, in their order.
    function_names : sequence of str, optional
        Names of the F input columns (for labels; forward then checks F).
    freq0 : int, default 0
        0-based centre frequency of the window (the authors' ``freqs0 = 1``).
    learn_tau : bool, default False
        Learn ``log τ`` (an ``nn.Parameter`` of shape (T,)).
    window : {"heat", "rbf"}, default "heat"
        "rbf" adds ``n_window_params`` learnable log-domain RBF weights per τ.
    n_window_params : int, default 4
    chunk_size : int, optional
        Vertices per chunk (default: from ``max_chunk_elements``).
    max_chunk_elements : int
        Bound on each chunk's largest temporary, in float64 elements (8 bytes: a float32
        temporary holds twice as many).
    checkpoint : bool, default False
        Recompute chunks during backward instead of storing them.
    window_norm : bool, default True
        Divide each translated window by its norm (the authors' code). ``False`` computes the
        paper's formula, Eqs. (10)–(12), without that per-vertex normalisation (spec §12.6).

    Shapes
    ------
    - input ``f``: (N, F) or (B, N, F); ``bases``: :class:`SpectralBases` (one shape; with a
      (B, N, F) input every function batch uses it) or :class:`BatchedBases` of B shapes.
    - output: (N, C) or (B, N, C), dtype of ``f``; channel order τ → operator → function
      (→ frequency k), see :attr:`channel_names`. Padded vertices are 0.

    Precision: the window, per-vertex norms, TWP sums and channel norms are float64; the large
    matmuls use the dtype of ``f``. ``taus`` and the window parameters are created in float64;
    ``module.float()`` / ``.to(dtype)`` cast them like any buffer/parameter.
    """

    OUTPUTS = _OUTPUTS
    WINDOWS = _WINDOWS

    def __init__(
        self,
        taus: Sequence[float] = (0.002, 0.05),
        n_eig: int | None = None,
        output: str = "twp",
        normalize: bool = True,
        operators: Sequence[OperatorLike] | None = None,
        function_names: Sequence[str] | None = None,
        freq0: int = 0,
        learn_tau: bool = False,
        window: str = "heat",
        n_window_params: int = 4,
        chunk_size: int | None = None,
        max_chunk_elements: int = DEFAULT_CHUNK_ELEMENTS,
        checkpoint: bool = False,
        window_norm: bool = True,
    ) -> None:
        super().__init__()
        validate({"taus": taus, "n_eig": n_eig, "output": output, "normalize": normalize,
                  "freq0": freq0, "learn_tau": learn_tau, "window": window,
                  "n_window_params": n_window_params, "chunk_size": chunk_size,
                  "max_chunk_elements": max_chunk_elements, "checkpoint": checkpoint},
                 LAYER_CONSTRAINTS, "AWFTLayer")
        if n_eig is not None and freq0 >= n_eig:
            raise invalid("AWFTLayer", "freq0", f"< n_eig = {n_eig}", freq0)
        taus_t = torch.as_tensor(taus, dtype=torch.float64).reshape(-1)
        self.n_eig = None if n_eig is None else int(n_eig)
        self.output = output
        self.normalize = bool(normalize)
        self.operators = None if operators is None else [_canon(o) for o in operators]
        self.function_names = None if function_names is None else [str(s) for s in function_names]
        self.freq0 = int(freq0)
        self.learn_tau = bool(learn_tau)
        self.window = window
        self.n_window_params = int(n_window_params)
        self.chunk_size = chunk_size
        self.max_chunk_elements = int(max_chunk_elements)
        self.checkpoint = bool(checkpoint)
        self.window_norm = bool(window_norm)
        self._init_taus = taus_t.clone()
        self._seen_configs: list[OperatorConfig] | None = None
        self._seen_n_functions: int | None = None
        self._seen_k: int | None = None
        if self.learn_tau:
            self.log_tau = nn.Parameter(taus_t.log())
        else:
            self.register_buffer("tau_values", taus_t.clone())
        if window == "rbf":
            self.window_weights = nn.Parameter(
                torch.zeros(taus_t.numel(), self.n_window_params, dtype=torch.float64)
            )
        else:
            self.register_parameter("window_weights", None)

    # -- parameters ------------------------------------------------------------------------

    def reset_parameters(self) -> None:
        """Back to the initial τ and a plain heat window (β = 0)."""
        with torch.no_grad():
            if self.learn_tau:
                self.log_tau.copy_(self._init_taus.log())
            else:
                self.tau_values.copy_(self._init_taus)
            if self.window_weights is not None:
                self.window_weights.zero_()

    @property
    def taus(self) -> Tensor:
        """Current window scales τ, shape (T,)."""
        return self.log_tau.exp() if self.learn_tau else self.tau_values

    @property
    def n_taus(self) -> int:
        return int(self._init_taus.numel())

    # -- labels ----------------------------------------------------------------------------

    def _configs_for_labels(self) -> list[OperatorConfig]:
        if self.operators is not None:
            return list(self.operators)
        if self._seen_configs is not None:
            return list(self._seen_configs)
        raise RuntimeError(
            "AWFTLayer: channel labels need the operators: pass operators=... or run forward once"
        )

    def _functions_for_labels(self) -> list[str] | int:
        if self.function_names is not None:
            return list(self.function_names)
        if self._seen_n_functions is not None:
            return self._seen_n_functions
        raise RuntimeError(
            "AWFTLayer: channel labels need the functions: pass function_names=... or run "
            "forward once"
        )

    def channel_labels(self) -> list[dict[str, Any]]:
        """One dict per output channel, in output order τ → operator → function (→ k).

        Keys: ``index, tau, alpha, theta (radians), theta_deg, isotropic, function, freq0,
        name`` and, for coefficient outputs, ``k``.
        """
        n_freq = None
        if self.output != "twp":
            n_freq = self.n_eig if self.n_eig is not None else self._seen_k
            if n_freq is None:
                raise RuntimeError("AWFTLayer: pass n_eig=... or run forward once")
        taus = self.taus.detach()
        taus = self._init_taus if taus.device.type == "meta" else taus.to("cpu", torch.float64)
        return channel_labels(
            taus, self._configs_for_labels(), self._functions_for_labels(), n_freq, self.freq0
        )

    @property
    def channel_names(self) -> list[dict[str, Any]]:
        """Same as :meth:`channel_labels` (each dict's ``name`` is a short string label)."""
        return self.channel_labels()

    def out_channels(self, n_functions: int | None = None, n_operators: int | None = None) -> int:
        """Number C of output channels for F functions and O operators (defaults: as known)."""
        if n_functions is None:
            fl = self._functions_for_labels()
            n_functions = fl if isinstance(fl, int) else len(fl)
        if n_operators is None:
            n_operators = len(self._configs_for_labels())
        c = self.n_taus * int(n_operators) * int(n_functions)
        if self.output != "twp":
            k = self.n_eig if self.n_eig is not None else self._seen_k
            if k is None:
                raise RuntimeError("AWFTLayer: pass n_eig=... or run forward once")
            c *= k
        return c

    def extra_repr(self) -> str:
        ops = "all" if self.operators is None else len(self.operators)
        return (
            f"taus={self._init_taus.tolist()}, n_eig={self.n_eig}, output={self.output!r}, "
            f"normalize={self.normalize}, operators={ops}, freq0={self.freq0}, "
            f"learn_tau={self.learn_tau}, window={self.window!r}"
            + ("" if self.window_norm else ", window_norm=False")
        )

    # -- forward ---------------------------------------------------------------------------

    def _operator_plan(
        self, configs: Sequence[OperatorConfig]
    ) -> tuple[list[int], list[int] | None, list[int] | None]:
        """Which operators of the bases to compute, and how the output maps to them.

        Returns ``(computed, order, slots)``: the positions in ``configs`` of the distinct
        operators of :attr:`operators`, ascending (so that "all, in any order" is a view of the
        bases, not a copy of their (O, N, K) eigenvectors); ``order``, those operators in order
        of first appearance as indices into ``computed`` (the layout the channels are
        normalised in, as when they were computed in that order); and ``slots``, each output
        operator slot as an index into ``order``. ``order`` and ``slots`` are ``None`` where
        they are the identity.
        """
        if self.operators is None:
            return list(range(len(configs))), None, None
        where = _find_operators(configs, self.operators)
        first = _unique(where)  # distinct, in order of first appearance
        computed = sorted(first)
        order = [computed.index(i) for i in first]
        slots = [first.index(i) for i in where]
        identity = list(range(len(computed)))
        return (computed, None if order == identity else order,
                None if slots == identity else slots)

    def _resolve_bases(
        self,
        bases: SpectralBases | BatchedBases,
        device: torch.device,
        dtype: torch.dtype,
    ) -> tuple[Tensor, Tensor, Tensor, Tensor, Tensor | None, list[OperatorConfig], bool,
               list[int] | None, list[int] | None]:
        """Tensors ``evecs (B,O,N,K), evals, mass, area, mask``, the configs, order and slots.

        With ``operators`` set, each distinct operator is selected once (in the bases' order,
        see :meth:`_operator_plan`); :meth:`forward` maps the channels to the output slots.
        """
        if isinstance(bases, SpectralBases):
            computed, order, slots = self._operator_plan(bases.configs)
            idx = None if computed == list(range(len(bases.configs))) else computed
            evecs, evals, mass, area = bases_tensors(bases, idx, self.n_eig, dtype=dtype,
                                                     device=device)
            configs = [canonical_config(bases.configs[i].alpha, bases.configs[i].theta)
                       for i in computed]
            return (evecs[None], evals[None], mass[None], area[None], None, configs, True,
                    order, slots)
        if isinstance(bases, BatchedBases):
            computed, order, slots = self._operator_plan(bases.configs)
            if computed != list(range(bases.n_operators)):
                bases = bases.select([bases.configs[i] for i in computed])
            if self.n_eig is not None:
                bases = bases.truncate(self.n_eig)
            bases = bases.to(device, dtype)
            return (
                bases.evecs,
                bases.evals,
                bases.mass,
                bases.area,
                bases.mask,
                list(bases.configs),
                False,
                order,
                slots,
            )
        raise TypeError(
            f"AWFTLayer: bases must be SpectralBases or BatchedBases, got {type(bases).__name__}"
        )

    def spectral_window(self, evals: Tensor, area: Tensor) -> Tensor:
        """The window ĝ, shape (B, O, T, K), float64, for ``evals (B,O,K)``, ``area (B,)``."""
        log_mod = None
        if self.window_weights is not None:
            log_mod = rbf_log_modulation(evals, area, self.window_weights, self.freq0)
        taus = self.taus.to(device=evals.device, dtype=torch.float64)
        return heat_window(evals, area, taus, self.freq0, log_mod)

    def forward(
        self,
        f: Tensor,
        bases: SpectralBases | BatchedBases,
        mask: Tensor | None = None,
    ) -> Tensor:
        """Descriptor of the functions ``f`` on ``bases``.

        Parameters
        ----------
        f : Tensor of shape (N, F) or (B, N, F)
        bases : SpectralBases or BatchedBases
        mask : Tensor of shape (B, N) or (N,), bool, optional
            Extra vertex mask (combined with the BatchedBases mask).

        Returns
        -------
        Tensor of shape (N, C) or (B, N, C)
        """
        if not torch.is_tensor(f) or not f.is_floating_point():
            raise TypeError(
                "AWFTLayer: f must be a floating-point tensor of shape (N, F) or (B, N, F)"
            )
        if f.ndim not in (2, 3):
            raise ValueError(
                f"AWFTLayer: f must have shape (N, F) or (B, N, F), got {tuple(f.shape)}"
            )
        unbatched = f.ndim == 2
        fb = f[None] if unbatched else f
        evecs, evals, mass, area, bmask, configs, single, order, slot_list = self._resolve_bases(
            bases, fb.device, fb.dtype
        )
        bsz, n_f = fb.shape[0], fb.shape[-1]
        if single and bsz > 1:
            evecs = evecs.expand(bsz, *evecs.shape[1:])
            evals = evals.expand(bsz, *evals.shape[1:])
            mass = mass.expand(bsz, -1)
            area = area.expand(bsz)
        if evecs.shape[0] != bsz:
            raise ValueError(
                f"AWFTLayer: bases hold {evecs.shape[0]} shapes but f has batch size {bsz}"
            )
        if fb.shape[1] != evecs.shape[2]:
            raise ValueError(
                f"AWFTLayer: f has {fb.shape[1]} vertices, the bases have {evecs.shape[2]}"
            )
        if self.function_names is not None and n_f != len(self.function_names):
            raise ValueError(
                f"AWFTLayer: expected {len(self.function_names)} input functions "
                f"({self.function_names}), got {n_f}"
            )
        if self.freq0 >= evecs.shape[-1]:
            raise ValueError(f"AWFTLayer: freq0={self.freq0} but only {evecs.shape[-1]} eigenpairs")
        if mask is not None:
            mask = mask.to(device=fb.device, dtype=torch.bool)
            mask = mask[None] if mask.ndim == 1 else mask
            mask = mask.expand(bsz, -1)
            bmask = mask if bmask is None else bmask & mask
        # the distinct operators are computed once each, in the bases' order; their channels
        # are put in order of first appearance (``order``, the layout the normalisation sees)
        # and copied to the output slots (the authors' layout has the isotropic block twice):
        # the per-channel normalisation commutes with that copy
        n_first = evecs.shape[1]
        first = list(range(n_first)) if order is None else order
        out_slots = list(range(n_first)) if slot_list is None else slot_list
        configs = [configs[first[i]] for i in out_slots]
        slots = None if slot_list is None else torch.as_tensor(slot_list, device=fb.device)
        self._seen_configs = configs
        self._seen_n_functions = n_f
        self._seen_k = int(evecs.shape[-1])

        window = self.spectral_window(evals, area)
        kw: dict[str, Any] = dict(
            mask=bmask,
            freq0=self.freq0,
            window=window,
            chunk_size=self.chunk_size,
            max_chunk_elements=self.max_chunk_elements,
            checkpoint=self.checkpoint,
            window_norm=self.window_norm,
        )
        if self.output == "twp":
            out = total_weighted_power(
                evecs, evals, mass, fb, area=area, normalize=self.normalize,
                operator_order=order, **kw
            )
            if slots is not None:  # channels (t, o, f) -> expand o
                b, n = out.shape[:2]
                out = out.reshape(b, n, window.shape[2], n_first, n_f).index_select(3, slots)
                out = out.reshape(b, n, -1)
        else:
            s = awft_coefficients(evecs, evals, mass, fb, area=area, **kw)  # (B,O,T,F,N,K)
            picked = [first[i] for i in out_slots]
            if picked != list(range(n_first)):
                s = s.index_select(1, torch.as_tensor(picked, device=fb.device))
            b, o, t, nf, n, k = s.shape
            s = s.permute(0, 4, 2, 1, 3, 5).reshape(b, n, t * o * nf * k)
            if self.output == "abs":
                s = s.abs()
            elif self.output == "squared":
                s = s * s
            out = normalize_channels(s, bmask, dim=1) if self.normalize else s
        return out[0] if unbatched else out


register("AWFTLayer", LAYER_CONSTRAINTS, lambda name, value: AWFTLayer(**{name: value}))
