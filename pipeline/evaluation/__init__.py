"""Feature evaluation for long-term navigation (thesis chapter 6, sections 6.8 to 6.11).

- :mod:`exanav.pipeline.evaluation.datasets`: the two dataset layouts (Stromovka 5 x 12 and the
  GRIEF ``season_XX`` layout), their images, ground-truth offsets and ordered pairs.
- :mod:`exanav.pipeline.evaluation.heading`: heading from one image pair, by histogram voting
  (6.10.3) or by epipolar geometry (6.10.2), and the Correct / Incorrect / Failure judge.
- :mod:`exanav.pipeline.evaluation.study`: the sweep over schemes, feature counts and methods.
- :mod:`exanav.pipeline.evaluation.executor`: tasks over local processes or a Dask cluster.
- :mod:`exanav.pipeline.evaluation.report`: tables, CSV, PNG plots and a Markdown summary.
- :mod:`exanav.pipeline.evaluation.cross_validation`: leave-one-group-out selection among
  candidates whose per-item scores are computed once (path detection, heading estimation).
"""
