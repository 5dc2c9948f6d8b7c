"""Outputs of a replay. Each sink is a context manager with ``write(tf: TrackedFrame)``, finalised on a
clean ``__exit__`` (nothing to call by hand) and discarded on an exception. Sinks are pure writers of what
the frames carry (the pipeline's stages have added field positions and sprays): none reads another, and
their order does not matter (the summary, which collects the others' ``summary()``, is finalised last).

- :class:`ObservationsSink`: ``observations.parquet``
- :class:`SprayLogSink`: ``spray_log.parquet`` / ``spray_log.csv``
- :class:`RerunSink`: ``pass.rrd``
- :class:`TracksSink`: ``tracks.txt`` (KITTI MOTS)
- :class:`SummarySink`: ``summary.json``

:class:`OutputDir` makes the whole folder atomic; :class:`Fanout` drives several sinks as one and
:class:`Background` writes them in a second thread. ``plants.parquet`` / ``plants.csv`` are no sink's: the
plant table is computed after the drive from ``observations.parquet`` (:mod:`replay.sinks.plants`,
:func:`replay.finalize.finalize_outputs`).
"""

from replay.sinks.fanout import Background, Fanout
from replay.sinks.observations import ObservationsSink
from replay.sinks.outdir import OutputDir
from replay.sinks.plants import PlantTableConfig
from replay.sinks.spray import SprayLogSink
from replay.sinks.summary import SummarySink, fingerprint
from replay.sinks.tracks import TracksSink

__all__ = [
    "Background",
    "Fanout",
    "ObservationsSink",
    "OutputDir",
    "PlantTableConfig",
    "SprayLogSink",
    "SummarySink",
    "TracksSink",
    "fingerprint",
]
