"""Neutral utilities of every layer: atomic file writes (:mod:`hexloc._io.files`) and the
lifetime of worker processes (:mod:`hexloc._io.processes`). Nothing here imports the rest
of hexloc."""
