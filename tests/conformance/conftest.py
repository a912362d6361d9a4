"""The conformance suite's fixtures; the generator lives in ``conformance.generate``.

The long sweep is marked ``slow``: like the project's other long sweeps it runs only when
asked for (``-m slow``; the skip lives in ``tests/conftest.py``)."""
