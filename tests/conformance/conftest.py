"""The conformance suite's fixtures: the generator lives in ``conformance.generate``."""
