"""``exanav demo``: the whole system in the simulator, as a report folder.

:mod:`~pipeline.demo.session` teaches a world route with the hybrid experiment's scripted
operator and replays it for loops (:func:`teach_phase`, :func:`replay_phase`);
:mod:`~pipeline.demo.report` writes ``report.md``, the pictures
(:mod:`~pipeline.demo.plots`) and the map; :mod:`~pipeline.demo.kernel_table` times the
perception kernels on one photograph for the report's last section.
"""

from pipeline.demo.session import DemoSettings, Replayed, Taught, replay_phase, teach_phase

__all__ = ["DemoSettings", "Replayed", "Taught", "replay_phase", "teach_phase"]
