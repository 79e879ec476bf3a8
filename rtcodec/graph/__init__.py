"""Window codings over the base mesh's graph: a window's piece labels (LABM, :mod:`.labels`) and
its small vertices' predictors (SMAL coding 3, :mod:`.predictors`), range coded in an order fixed
by :class:`~rtcodec.graph.labels.LabelGraph` (mesh edges and twin vertices).

They use the base-mesh package's range coder; the base-mesh package (:mod:`rtcodec.mesh`) knows
nothing of them, nor of chunks.
"""
