"""Map data types (landmark segment maps, topological maps) and their file formats.

- :mod:`maps.landmarks`: the landmark segment map of chapter 5 (``Route``, ``Segment``).
- :mod:`maps.io`: its text (``.txt``) and binary (``.lmap``) files; ``MapFormatError``.
- :mod:`maps.topological`: the hybrid method's topological map of chapter 7
  (``TopologicalMap``, ``Node``, ``Edge``, ``Step``).
- :mod:`maps.topological_io`: its files (``NAME.hmap`` manifest, ``NAME.nodes/*.lmap``).
- :mod:`maps.store`: the maps directory of named maps of both kinds (``MapStore``).
- :mod:`maps.names`: the naming rule for maps, nodes and edges.
- :mod:`maps.atomic`: atomic file writes.

Nothing here imports ``pipeline``.
"""
