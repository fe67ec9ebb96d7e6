"""Synthetic FAUST-style humans: no files, exact ground truth, exact left-right symmetry.

Layer 4 (:class:`SyntheticHumans` is a :class:`torch.utils.data.Dataset`); the geometry is
numpy / scipy, float64.  It is the default data of the demo and of most tests, so the defaults
are small (2,402 vertices per shape, generated in about 15 ms).

Construction
------------
1. **Coarse body** (a quad mesh of 152 vertices, :func:`coarse_body`): a box-grid torso
   (4 × 3 × 1 cells, the plane x = 0 a grid line) from which two arms, two legs and a neck/head
   are extruded ring by ring (each ring placed on an ellipse around the limb axis).  The
   subject's proportions (:class:`SubjectParams`) move the rings; the connectivity never
   changes.  Every coarse vertex gets skinning weights over the bones of :data:`BONES`
   (joint rings are split 50/50 between the two bones).
2. **Mirror permutation**: the coarse vertex set is symmetric about x = 0 by construction
   (right limbs are built with mirrored frames); the permutation is read off the coordinates
   and the coordinates are then symmetrised *exactly* (``v[perm] == v * (-1, 1, 1)`` bit for
   bit).  Quads never straddle the plane and are triangulated by a mirror-invariant diagonal
   rule, so the triangle mesh is symmetric too.
3. **Loop subdivision** (``resolution`` levels, the sparse operator ``S`` is kept): positions
   and skinning weights are both mapped by ``S``; the permutation is carried over the edges
   (edge (a, b) -> edge (perm a, perm b)), and the subdivided positions are symmetrised again.
   The result is a closed, consistently (outward) oriented, single-component manifold of genus
   0 whose mirror map is an exact involution.
4. **Posing** (:class:`PoseParams`, :func:`pose_vertices`): dual-quaternion skinning (no
   candy-wrapper collapse, so near-isometric) of a forward-kinematics skeleton: shoulders,
   elbows, wrists, hips, knees, spine, neck and head.  Poses are drawn asymmetrically (one arm
   raised, the other lowered; the legs bent differently; the head turned) so that left and
   right must be told apart.  Pose ``p`` has the same joint angles for every subject, as in
   FAUST.

Frame: y up, the body faces +z, its left side is +x (the FAUST convention); units ≈ metres.
"""

from torch_awft.data.synthetic.body import coarse_body
from torch_awft.data.synthetic.dataset import SyntheticHumans
from torch_awft.data.synthetic.posing import pose_vertices
from torch_awft.data.synthetic.skeleton import BONE_MIRROR, BONES, PoseParams, SubjectParams
from torch_awft.data.synthetic.template import synthetic_template
from torch_awft.geometry.subdivision import loop_subdivision

__all__ = [
    "BONES",
    "BONE_MIRROR",
    "PoseParams",
    "SubjectParams",
    "SyntheticHumans",
    "coarse_body",
    "loop_subdivision",
    "pose_vertices",
    "synthetic_template",
]

