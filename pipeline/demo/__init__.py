"""``exanav demo``: the whole system in the simulator, as a report folder.

:mod:`~exanav.pipeline.demo.session` teaches a world route with the hybrid experiment's scripted
operator and replays it for loops (:func:`teach_phase`, :func:`replay_phase`);
:mod:`~exanav.pipeline.demo.report` writes ``report.md``, the pictures
(:mod:`~exanav.pipeline.demo.plots`) and the map; :mod:`~exanav.pipeline.demo.kernel_table` times
the perception kernels on one photograph for the report's last section.
"""

from exanav.pipeline.demo.session import DemoSettings, Replayed, Taught, replay_phase, teach_phase

__all__ = ["DemoSettings", "Replayed", "Taught", "replay_phase", "teach_phase"]
