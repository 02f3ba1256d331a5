"""The one place where the follower's device work differs between devices.

A :class:`Scheduler` runs a piece of per-frame work (a function that only launches
kernels and copies between preallocated buffers) eagerly on the CPU; on CUDA it records
the piece into a CUDA graph the first time and replays the graph afterwards, so a frame
costs a few graph launches and waits. Stages hand it their work; none asks which device
it runs on.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import warp as wp

__all__ = ["Recording", "Scheduler"]

_log = logging.getLogger(__name__)


@dataclass
class Recording:
    """The recorded graph of one piece of work, once captured (``tried``: capture was tried)."""

    graph: Any = None
    tried: bool = False


class Scheduler:
    """Eager launches on the CPU, recorded CUDA graphs on CUDA.

    Parameters
    ----------
    device : str or warp Device
        Where the work runs.
    graphs : bool, optional
        Record and replay graphs (default: on CUDA devices; True needs one).
    """

    def __init__(self, device: Any, *, graphs: bool | None = None) -> None:
        self.device = wp.get_device(device)
        self.graphs = self.device.is_cuda if graphs is None else bool(graphs)
        if self.graphs and not self.device.is_cuda:
            raise ValueError(f"graphs=True needs a CUDA device, not {self.device}")

    def run(self, recording: Recording, work: Callable[[], None]) -> None:
        """Run ``work``: replay its graph when there is one, else launch it (and record it)."""
        if recording.graph is not None:
            wp.capture_launch(recording.graph)
            return
        work()  # eager: compiles, allocates, and gives this frame's result
        if not self.graphs or recording.tried:
            return
        recording.tried = True
        try:
            with wp.ScopedCapture(device=self.device, force_module_load=False) as capture:
                work()
        except RuntimeError as exc:  # a capture Warp cannot make: stay eager
            _log.info("graph capture failed, launching eagerly: %s", exc)
            return
        recording.graph = capture.graph

    def wait(self) -> None:
        """Wait for the work launched so far (nothing to wait for on the CPU)."""
        if self.device.is_cuda:
            wp.synchronize_stream(wp.get_stream(self.device))

    def host(self, shape: tuple[int, ...], dtype: Any) -> tuple[wp.array, np.ndarray]:
        """Return a host buffer (pinned with CUDA: graphs copy it asynchronously) and its view."""
        arr = wp.zeros(shape, dtype=dtype, device="cpu", pinned=self.device.is_cuda)
        return arr, arr.numpy()

    def lanes(self, n: int) -> int:
        """Return the threads that share one row's loop: ``n`` on CUDA, 1 on the CPU.

        On CUDA neighbouring lanes read neighbouring pixels; Warp's CPU backend runs the
        threads one after another, where one thread per row costs least.
        """
        return n if self.device.is_cuda else 1

    def dim(self, known: int, capacity: int) -> int:
        """Return the threads of a per-segment launch.

        The capacity when recorded (K is only on the device then), else exactly ``known``.
        """
        return capacity if self.graphs else max(1, known)
