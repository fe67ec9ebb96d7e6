"""Applications built on the AWFT descriptors (layer 5): consensus segmentation, salient points.

The modules are imported explicitly (``from torch_awft.apps.segmentation import ...``); this
package file imports nothing.
"""
