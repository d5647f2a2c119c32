"""Plotting (matplotlib, Agg): pictures of robots and results. Depends on the core only."""
