"""Input functions f (N, Q) for the WFT/AWFT descriptors (spec §9, protocols §3.1, §3.4).

Layer 2 of the package: numpy only, float64 throughout, no torch.  One module per concern:

:mod:`~torch_awft.geometry.functions.reference`
    The *authors'-parity recipes*, reproducing the authors' MATLAB release to ~1e-13
    (spec §14.4): :func:`geometry_vectors_reference` (Gaussian bumps, §9.1),
    :func:`hks_reference` (§9.2), :func:`wks_reference` (§9.3), :func:`fiedler` (§9.5) and the
    column-80 input functions :func:`hks_input_function`, :func:`wks_input_function`.  They take
    the **raw** isotropic eigenpairs ``evals (K,)`` (λ ≥ 0 ascending, λ₁ ≈ 0), ``evecs (N, K)``
    (A-orthonormal, ``evecs.T @ (mass[:, None] * evecs) ≈ I``) and the lumped ``mass (N,)``, and
    apply internally the authors' ``L1`` scaling of spec §8::

        S = mass.sum();   L1.evals = λ / S;   L1.evecs = Φ / √S;   L1.A = mass / S

    (not the unit-area rescaling: it divides where a rescale multiplies).  Because of it they
    are *not* scale-invariant: scaling a shape by ``s`` multiplies the reference HKS and geovec
    by ``s**-4`` and changes the WKS in a non-trivial way (the 1e-6 floor and the division of a
    log by 1.02, spec §9.3).
:mod:`~torch_awft.geometry.functions.general`
    The *general (robust) versions* with the defaults of protocols §3.1/§3.4: :func:`hks`
    (Sun et al. 2009), :func:`wks` (Aubry et al. 2011), :func:`geometry_vectors` (Litman &
    Bronstein 2014, cubic B-splines).  Given ``mass`` they first convert the eigenpairs to the
    unit-area convention (λ̃ = S λ, φ̃ = √S φ), which makes explicit times/energies unit-area
    quantities and the default outputs scale-invariant.
:mod:`~torch_awft.geometry.functions.pointwise`
    Curvature-based functions (:func:`shape_index`, :func:`mean_curvature`,
    :func:`gaussian_curvature`, :func:`log_curvature`) on plain principal-curvature arrays, and
    the trivial ones (:func:`constant`, :func:`coordinates`, :func:`normal_components`).
:mod:`~torch_awft.geometry.functions.registry`
    :func:`input_functions` assembles a (N, Q) matrix from the names used by the authors' demo
    (spec §1), e.g. ``["geovec1", "geovec3", "Constant", "Fiedler", "ShapeIndex", "HKS", "WKS"]``.

Selecting the parity versions: the one switch
---------------------------------------------
The two families are never mixed under one name.  A caller picks the family by *function*: the
``*_reference`` functions (and :func:`fiedler`, ``*_input_function``) are the authors' recipes,
:func:`hks` / :func:`wks` / :func:`geometry_vectors` the general ones.  Where one function
covers both behaviours, the switch is the keyword ``parity: bool = False`` and nothing else:

* :func:`shape_index` (``parity=True``: the authors' NaN at flat points, silently; default: 0
  with a warning);
* :func:`input_functions` (``parity`` is passed to every name whose authors' and robust results
  differ, today ``ShapeIndex``).  Its spectral names (``geovecJ``, ``HKS``, ``WKS``,
  ``hks:i``, ``wks:i``, ``Fiedler``) denote the authors' recipes in every mode, as in the
  authors' demo.

(The other stages have their own mode switches: ``principal_curvature(mode="reference")``,
``eigenpairs(method="eigsh")`` and the ``frames="reference"`` of the descriptor presets.)
"""

from torch_awft.geometry.functions.general import (
    bspline_basis,
    cubic_bspline,
    geometry_vectors,
    hks,
    hks_default_times,
    wks,
)
from torch_awft.geometry.functions.pointwise import (
    LOG_OFFSETS,
    constant,
    coordinates,
    gaussian_curvature,
    log_curvature,
    mean_curvature,
    normal_components,
    shape_index,
)
from torch_awft.geometry.functions.reference import (
    WKSGrid,
    fiedler,
    geometry_vectors_reference,
    hks_input_function,
    hks_reference,
    hks_reference_times,
    wks_input_function,
    wks_reference,
    wks_reference_grid,
)
from torch_awft.geometry.functions.registry import FUNCTION_NAMES, input_functions

__all__ = [
    "FUNCTION_NAMES",
    "LOG_OFFSETS",
    "WKSGrid",
    "bspline_basis",
    "constant",
    "coordinates",
    "cubic_bspline",
    "fiedler",
    "gaussian_curvature",
    "geometry_vectors",
    "geometry_vectors_reference",
    "hks",
    "hks_default_times",
    "hks_input_function",
    "hks_reference",
    "hks_reference_times",
    "input_functions",
    "log_curvature",
    "mean_curvature",
    "normal_components",
    "shape_index",
    "wks",
    "wks_input_function",
    "wks_reference",
    "wks_reference_grid",
]
