"""The data that passes between the compiler's stages, and nothing else (no I/O, no algorithms).

Each module holds one stage's product as frozen dataclasses, with its meaning in the
docstrings:

* :mod:`~snncompiler.ir.graph`: the frontends' :class:`~snncompiler.ir.graph.Graph`;
* :mod:`~snncompiler.ir.qgraph`: the quantize stage's ``QuantizedGraph``;
* :mod:`~snncompiler.ir.partitioning`: the partition stage's ``Partitioning``;
* :mod:`~snncompiler.ir.placement`: the place stage's ``Placement``;
* :mod:`~snncompiler.ir.tables`: the emit stage's ``Tables``;
* :mod:`~snncompiler.ir.event_map`: input address (paper Eq. 3) to input axons.

Everything else imports these; they import nothing of the package but
:mod:`snncompiler.errors`.
"""
