"""The asynchronous robot loop (paper III-E): events in as they arrive, one action per window.

camera / recording / UDP -> :mod:`~snncompiler.runtime.sources` -> closed 1 ms steps
(:mod:`~snncompiler.runtime.assemble`) -> bounded queue (:mod:`~snncompiler.runtime.queue`)
-> the build's network, one step at a time (:mod:`~snncompiler.runtime.windows`) -> the
Eq. 21 action -> the chassis (:mod:`~snncompiler.runtime.chassis`). :class:`Runtime` is the
loop for a caller that feeds event arrays itself; :func:`run_loop` runs a source in a thread.
Nothing here imports torch or matplotlib.
"""

from snncompiler.runtime.loop import LoopReport, Runtime, run_loop
from snncompiler.runtime.sources import CameraSource, RecordingSource, UdpSource, open_source
from snncompiler.runtime.windows import WindowResult

__all__ = ["Runtime", "run_loop", "LoopReport", "WindowResult", "RecordingSource", "UdpSource",
           "CameraSource", "open_source"]
