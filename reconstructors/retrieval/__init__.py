"""Image retrieval for loop-candidate pairs: global descriptors and top-k search.

COLMAP's vocabulary-tree loop detection needs a pre-trained vocabulary file
that cannot be built or downloaded offline, so the project ships its own
retrieval.  The interface is deliberately small so that other users (the
``wildslam`` loop closure, a learned NetVLAD) can reuse or replace it:

* :class:`GlobalDescriptor` — ``fit(local_descriptors, seed)`` learns whatever
  the descriptor needs (a vocabulary) from a list of per-image local
  descriptor arrays; ``describe(local_descriptors)`` turns one image's local
  descriptors into one L2-normalised global vector.  A learned descriptor that
  works on pixels instead can implement ``fit`` as a no-op and accept any
  per-image input it wants.
* :class:`VLAD` and :class:`BagOfWords` — implementations over SIFT/RootSIFT
  descriptors with a vocabulary trained by seeded k-means on the sequence's
  own descriptors.
* :func:`top_k_pairs` — cosine similarity top-k, excluding temporal neighbours.
"""

from __future__ import annotations

from reconstructors.retrieval.descriptors import (BagOfWords, GlobalDescriptor, VLAD, kmeans, make_descriptor,
                                                  root_sift)
from reconstructors.retrieval.search import similarity_matrix, top_k_pairs

__all__ = ["BagOfWords", "GlobalDescriptor", "VLAD", "kmeans", "make_descriptor", "root_sift",
           "similarity_matrix", "top_k_pairs"]
