"""Which correspondences vote in the study's histogram voting (``--voting``).

Histogram voting (thesis 6.10.3, :func:`exanav.pipeline.evaluation.heading.histogram_voting`)
counts the horizontal displacements of tentative correspondences. The votes themselves
are built by the one function the replayer uses too,
:func:`exanav.pipeline.landmarks.matching.heading_votes` (configured by a
:class:`~exanav.pipeline.landmarks.matching.VoteConfig`); ``--voting`` picks the family:

- ``"matches"``: the protocol's matches, one unit vote each (the thesis: one-way ratio
  test 0.8; GRIEF: mutual nearest neighbours). A feature whose true partner is not its
  single nearest descriptor cannot vote, and across seasons that is most of them.
- ``"knn"``: every feature of either image votes with each of its ``k`` nearest
  descriptors in the other image (no ratio test, no mutual check). A wrong candidate
  lands at a displacement spread over the image width, a near-flat floor; a true partner
  ranked 2nd to 4th still lands in the true bin. But a repeated structure (windows, a
  fence) makes its copies each other's near candidates, and their votes pile up at the
  period's shift instead of spreading.
- ``"weighted"`` (the default, the replayer's): both, the matches weighted
  ``match_weight`` above the candidates' unit votes: across seasons the candidates still
  find the true bin, and against repeated structure the distinctive matches keep the
  lead (docs/FEATURES.md measures both).
"""

from __future__ import annotations

from exanav.pipeline.landmarks.matching import PRODUCT_VOTES, VOTINGS

__all__ = ["CV_KNN", "CV_MATCH_WEIGHTS", "DEFAULT_KNN", "DEFAULT_MATCH_WEIGHT", "VOTINGS"]

#: Candidates per feature and direction of the product estimator.
DEFAULT_KNN = int(PRODUCT_VOTES.knn)
#: Weight of a match's vote in the product estimator (a candidate's is 1).
DEFAULT_MATCH_WEIGHT = float(PRODUCT_VOTES.match_weight)
#: The grid the default was chosen from (``eval-features --cv``): k and match weights.
CV_KNN: tuple[int, ...] = (1, 2, 4, 6, 8)
CV_MATCH_WEIGHTS: tuple[float, ...] = (0.0, 1.0, 2.0, 4.0, 8.0, 16.0)
