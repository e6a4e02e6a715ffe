"""Probabilistic models: example networks (pgmpy) and, in later modules, Pyro models with priors."""
