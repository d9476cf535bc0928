"""The navigation policy: IR → yaw and pitch classes (behaviour cloning, DAgger, the Navigator).

Modules: ``meta`` (checkpoint metadata, no torch), ``model`` (network, checkpoints), ``loss``,
``data`` (labelled IR datasets), ``train`` (``uivnav train-policy``), ``onnx_policy`` (export,
ONNX Runtime session), ``navigator`` (the pipeline, controllers, ``uivnav bench pipeline``),
``dagger`` (``uivnav dagger``).
"""
