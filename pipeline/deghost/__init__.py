"""Deghosting: replace moving content by a reference exposure."""

from pipeline.deghost.consistency import DeghostParams, feather, find_ghosts

METHODS = {"consistency": find_ghosts}

__all__ = ["METHODS", "DeghostParams", "feather", "find_ghosts"]
