"""Shared fuzzing kit for the reliability tests: mutation strategies, tiny valid corpora, reader targets.

``mutations`` (hypothesis strategies over byte-level edits) -> ``apply`` them to a small valid file
from ``corpus`` -> hand the result to a ``Target`` (a loader plus the schema check its result must
pass). The property every target must hold: a correct load, or :class:`InputError`.
"""
