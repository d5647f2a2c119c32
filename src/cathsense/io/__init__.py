"""File formats and recordings: MCAP logs of runs (:mod:`cathsense.io.recording`)."""
