"""Benchmarks that print figures (``make benchmark``); no other package imports them."""
