"""The one owner of UIVNav's file formats (docs/design.md): the dataset folder and its
``frames.csv`` and ``labels.csv``, site-map YAML + PNG files, and the image codecs.

It sits just above the base modules (``errors``, ``files``, ``actions``) and below every
pipeline stage: it reads and writes plain records and arrays, and imports no stage.
"""
