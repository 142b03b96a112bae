"""Versions recorded in every result's provenance.

MODEL_VERSION changes whenever a change to the engine can change a result for the
same spec; it is part of every spec hash, so the shared store never mixes models.
"""
from importlib import metadata

MODEL_VERSION = "fraglab-model-2"

try:
    FRAGLAB_VERSION = metadata.version("fraglab")
except metadata.PackageNotFoundError:  # running from a source tree without install
    FRAGLAB_VERSION = "0+unknown"
