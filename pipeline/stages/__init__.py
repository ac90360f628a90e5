"""One thin module per DVC stage: read its params section, call the library, write outputs
atomically, print a summary. Run as ``python -m pipeline.stages.<name>``."""
