"""Correspondence by nearest neighbours in descriptor space: describe shapes, build evaluation
pairs, run the metrics of :mod:`torch_awft.eval` for several methods.

Layer 5 (glue over datasets, descriptors and the evaluation package).

Methods
-------
``hks``, ``wks``, ``gps``, ``wft``, ``bmm``
    Baselines on the isotropic basis (presets of :mod:`torch_awft.nn.descriptors`).
``awft``
    The paper's 80-channel AWFT descriptor (``paper-awft80``), untrained.
``awft100``
    The authors' 100-channel layout (the isotropic block twice).
``awft+head:PATH``
    ``awft`` followed by a trained :class:`~torch_awft.nn.heads.DescriptorHead` checkpoint.

Pipelines (how descriptors become a vertex map X -> Y, :func:`run_evaluation`)
-----------------------------------------------------------------------------
Every map follows the direction convention of :mod:`torch_awft.spectral.maps` (``map[x]`` is
the vertex of Y matched to vertex ``x`` of X); :func:`torch_awft.match` runs the same code on
one pair.

``nn``
    Nearest neighbours in descriptor space (CMC, ROC, CQC, mean error, flip rate).
``fmap``, ``fmap+zoomout``
    A functional map on the isotropic bases from the descriptors, then its point map,
    optionally refined by ZoomOut (:mod:`torch_awft.spectral.fmaps`, ``FmapSettings``);
    ``fmap+orient``, ``fmap+orient+zoomout`` add the orientation term of Ren et al. 2018.
    Reported as ``<method>+fmap`` etc.; geodesic metrics only (no CMC / ROC).
``learned-fmap:CKPT``, ``learned-fmap+zoomout:CKPT``
    A trained deep functional-map model (:mod:`torch_awft.nn.fmap_net`; ``CKPT`` a checkpoint
    file or a shipped model name such as ``faust_r``): the point map from its features,
    optionally refined by ZoomOut.  The model computes its own inputs; reported as
    ``<input>+learned-fmap`` / ``<input>+learned-fmap+zoomout``.

Modules: :mod:`~.methods` (names, validation, heads, learned models), :mod:`~.describe`
(descriptors of samples), :mod:`~.maps` (the map pipelines), :mod:`~.evaluation` (datasets,
pairs, :func:`run_evaluation`); :mod:`torch_awft.apps.match` (one pair: :func:`torch_awft.match`)
and :mod:`torch_awft.apps.render` draw on them.
"""

from torch_awft.apps.correspondence.describe import (  # noqa: F401  (private: old import path)
    _bases_for,
    _describe_one,
    _isotropic_bases,
    describe_samples,
)
from torch_awft.apps.correspondence.evaluation import (  # noqa: F401
    _pair,
    _settings_dict,
    evaluation_pairs,
    make_dataset,
    run_evaluation,
)
from torch_awft.apps.correspondence.maps import _map_sources  # noqa: F401
from torch_awft.apps.correspondence.methods import (  # noqa: F401
    BASE_METHODS,
    PIPELINES,
    _apply_head,
    _load_fmap_model,
    _load_head,
    check_evaluation,
    method_preset,
    parse_pipelines,
)

__all__ = ["BASE_METHODS", "PIPELINES", "check_evaluation", "describe_samples",
           "evaluation_pairs", "make_dataset", "method_preset", "parse_pipelines",
           "run_evaluation"]
