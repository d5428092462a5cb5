"""Benchmarks that print figures (``make benchmark``); the solver never imports them."""
