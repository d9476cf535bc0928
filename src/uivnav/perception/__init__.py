"""Perception: depth and OOI segmentation nets, their datasets and training, ONNX inference, and
the SegDepth intermediate representation (Algorithm 1).

Modules: ``ir`` (Algorithm 1, numpy only), ``dataset`` (render / read dataset folders),
``nets`` (U-Nets and checkpoints), ``losses`` (berHu, soft Jaccard), ``train``, ``onnx_io``
(export, ONNX Runtime sessions) and ``infer`` (:class:`~uivnav.perception.infer.Perception`:
trained, user or ground-truth sources; benchmark, evaluation, stage pictures). Importing this
package loads only numpy; torch is imported by the modules that need it.
"""

from uivnav.perception.ir import DEFAULT_CMAP, segdepth

__all__ = ["DEFAULT_CMAP", "segdepth"]
