"""Map data types (landmark segment maps, topological maps) and their file formats.

- :mod:`exanav.maps.landmarks`: the landmark segment map of chapter 5 (``Route``, ``Segment``).
- :mod:`exanav.maps.io`: its text (``.txt``) and binary (``.lmap``) files; ``MapFormatError``.
- :mod:`exanav.maps.topological`: the hybrid method's topological map of chapter 7
  (``TopologicalMap``, ``Node``, ``Edge``, ``Step``).
- :mod:`exanav.maps.topological_io`: its files (``NAME.hmap`` manifest, ``NAME.nodes/*.lmap``).
- :mod:`exanav.maps.store`: the maps directory of named maps of both kinds (``MapStore``).
- :mod:`exanav.maps.names`: the naming rule for maps, nodes and edges.
- :mod:`exanav.maps.atomic`: atomic file writes.

Nothing here imports ``pipeline``.
"""
